"""Hypothesis profiles: local runs explore new random examples each time; CI (the ``CI``
environment variable is set) derandomizes, so a CI run is reproducible and a red one can be
replayed exactly. Stress a property locally with ``--hypothesis-seed=N`` for many N.
Fixture ``drawn``: the figures the plots save."""

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev")
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture
def drawn(monkeypatch) -> list:
    """The matplotlib figures the harvesting and MRCP plots save, in order (still written to
    their files), for tests that look inside a figure."""
    import analysis.plots
    import analysis.plots_mrcp

    figures: list = []
    for module in (analysis.plots, analysis.plots_mrcp):
        def keep(fig, path, save=module._save) -> None:
            figures.append(fig)
            save(fig, path)

        monkeypatch.setattr(module, "_save", keep)
    return figures
