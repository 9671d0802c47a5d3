"""Policies: plug-ins that listen to simulation events and decide (DESIGN.md section 4).

``make_policy(name, **params)`` builds a registered policy by name; ``POLICIES`` lists the
names. Built in: ``crh``, the new CRH controller of thesis Section 2.4 (:mod:`policies.crh`), and
``crh-original``, the original CRH of Section 2.3 (:mod:`policies.crh_original`). Register
another with :func:`register_policy`, or, for the command line (``edmas simulate --policy``), as
an entry point of the group ``edmas.policies`` of an installed package (``docs/policies.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

ENTRY_POINTS = "edmas.policies"
"""Installed packages add policies under this entry-point group: ``name = "module:factory"``."""

POLICIES: dict[str, Callable[..., Any]] = {}


def register_policy(name: str, factory: Callable[..., Any]) -> None:
    """Add a policy factory under ``name`` (unique)."""
    if name in POLICIES:
        raise ValueError(f"policy {name!r} is already registered")
    POLICIES[name] = factory


def make_policy(name: str, **params: Any) -> Any:
    """A new policy ``name`` with the given parameters; ``KeyError`` for an unknown name."""
    if name not in POLICIES:
        _builtin()
    return POLICIES[name](**params)


def policy_names() -> list[str]:
    """The names of the registered policies (the built-in ones included)."""
    _builtin()
    return sorted(POLICIES)


def _builtin() -> None:
    if "crh" not in POLICIES:
        from policies.crh import Crh

        register_policy("crh", Crh)
    if "crh-original" not in POLICIES:
        from policies.crh_original import CrhOriginal

        register_policy("crh-original", CrhOriginal)
    for entry in entry_points(group=ENTRY_POINTS):
        if entry.name not in POLICIES:
            try:
                factory = entry.load()
            except Exception as exc:  # a broken plug-in is named, not a traceback
                raise ValueError(f"policy {entry.name!r} ({entry.value}): cannot load: {exc}") from None
            register_policy(entry.name, factory)
