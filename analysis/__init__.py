"""Analysis layer of edmas: experiments, the replication runner, tables, figures, report and CLI.

Modules:

- :mod:`analysis.cli` -- the ``edmas`` command (``simulate``, ``run``, ``reproduce``, ``list``).
- :mod:`analysis.runner` -- seeded replications, serial or in local processes, resumable.
- :mod:`analysis.experiments` -- the registry of named experiments (thesis tables and figures).
- :mod:`analysis.plots` -- matplotlib figures of one simulation run.
- :mod:`analysis.report` -- exact, deterministic output files and the Markdown report.

Imports go one way: ``analysis -> policies -> models -> des``.
"""
