"""Policies: plug-ins that listen to simulation events and decide (docs/policies.md).

``make_policy(name, **params)`` builds a policy by name; :func:`policy_names` lists the names.
Built in: ``crh``, the new CRH controller of thesis Section 2.4 (:mod:`policies.crh`), and
``crh-original``, the original CRH of Section 2.3 (:mod:`policies.crh_original`). Register
another with :func:`register_policy`, or, for the command line (``edmas simulate --policy``), as
an entry point of the group ``edmas.policies`` of an installed package (``docs/policies.md``).

Plug-ins load lazily: listing the names imports nothing, and a plug-in that cannot be imported
fails only when it is asked for, so it never stops the other policies.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

ENTRY_POINTS = "edmas.policies"
"""Installed packages add policies under this entry-point group: ``name = "module:factory"``."""

BUILTIN = (EntryPoint("crh", "policies.crh:Crh", ENTRY_POINTS),
           EntryPoint("crh-original", "policies.crh_original:CrhOriginal", ENTRY_POINTS))
"""The built-in policies, declared like plug-ins so that they load only when asked for."""

POLICIES: dict[str, Callable[..., Any]] = {}
"""The factories registered in this process or loaded so far, by name."""


class UnknownPolicyError(KeyError, ValueError):
    """No policy of that name. A ``KeyError`` (a registry lookup), and a ``ValueError`` like the
    other mistakes in a policy's name or options; its message lists the known names."""

    def __str__(self) -> str:
        return str(self.args[0])  # KeyError's own str() would quote the message


def register_policy(name: str, factory: Callable[..., Any]) -> None:
    """Add a policy factory under ``name`` for this process. Registering the same factory again
    (same qualified name: a re-run notebook cell) replaces it; another factory under a name
    already taken (a built-in, an installed plug-in or an earlier registration) is refused."""
    if not callable(factory):
        raise TypeError(f"factory: must be callable, got {type(factory).__name__}")
    taken = (_qualified(POLICIES[name]) if name in POLICIES
             else next((f"{e.module}:{e.attr}" for e in _declared() if e.name == name), None))
    if taken is not None and taken != _qualified(factory):
        raise ValueError(f"name: policy {name!r} is already registered ({taken}); register "
                         f"{_qualified(factory)} under another name")
    POLICIES[name] = factory


def make_policy(name: str, /, **params: Any) -> Any:
    """A new policy ``name`` with the given parameters (see :func:`policy_factory`)."""
    return policy_factory(name)(**params)


def policy_factory(name: str) -> Callable[..., Any]:
    """The factory of policy ``name``, loaded if it is a plug-in not loaded yet. An unknown name
    is an :class:`UnknownPolicyError`; a plug-in that cannot be imported, a ``ValueError``."""
    if name not in POLICIES:
        entry = next((e for e in _declared() if e.name == name), None)
        if entry is None:
            known = policy_names()
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UnknownPolicyError(f"policy: unknown {name!r}{hint}; known: {', '.join(known)}")
        POLICIES[name] = _load(entry)
    return POLICIES[name]


def policy_names() -> list[str]:
    """The names of every policy: built in, installed as plug-ins (not imported) or registered."""
    return sorted(set(POLICIES) | {entry.name for entry in _declared()})


def _declared() -> list[EntryPoint]:
    """The built-in policies, then the installed plug-ins; the first of one name wins."""
    return [*BUILTIN, *entry_points(group=ENTRY_POINTS)]


def _load(entry: EntryPoint) -> Callable[..., Any]:
    """Import a declared policy's factory; a failure is one line naming the policy."""
    try:
        return entry.load()
    except Exception as exc:  # a broken plug-in is named, not a traceback
        problem = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"policy: {entry.name!r} ({entry.value}) cannot be loaded: "
                         f"{problem}") from exc


def _qualified(factory: Callable[..., Any]) -> str:
    """``module:qualname`` of a factory, as an entry point names it (its repr if it has no
    qualified name, e.g. a ``functools.partial``)."""
    qualname = getattr(factory, "__qualname__", None)
    return repr(factory) if qualname is None else f"{factory.__module__}:{qualname}"
