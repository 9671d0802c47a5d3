"""Analysis layer of edmas: experiments, the replication runner, tables, figures, report and CLI.

Modules:

- :mod:`analysis.cli` -- the ``edmas`` command (``simulate``, ``run``, ``reproduce``, ``list``).
- :mod:`analysis.runner` -- seeded replications, serial or in local processes, resumable.
- :mod:`analysis.experiments` -- the registry of named experiments (thesis tables and figures).
- :mod:`analysis.plots` -- matplotlib figures of one simulation run.
- :mod:`analysis.report` -- exact, deterministic output files and the Markdown report.

Imports go one way: ``analysis -> policies -> models -> des``.
"""

from importlib import metadata


def edmas_version() -> str:
    """The installed distribution's version, or a marker when running from an uninstalled tree
    (here, so that the CLI's parser gets it without importing pandas and matplotlib)."""
    try:
        return metadata.version("edmas")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"
