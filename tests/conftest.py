"""Hypothesis profiles: local runs explore new random examples each time; CI (the ``CI``
environment variable is set) derandomizes, so a CI run is reproducible and a red one can be
replayed exactly. Stress a property locally with ``--hypothesis-seed=N`` for many N."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev")
settings.load_profile("ci" if os.environ.get("CI") else "dev")
