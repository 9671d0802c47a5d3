"""The event record: what happened, when, to whom (docs/kernel.md)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Event:
    """One discrete event of a hybrid sample path.

    ``target`` and ``agent`` are 0-based indexes (``None`` where they do not apply).
    ``exogenous`` is True when the event time does not depend on the controllable parameters
    (an arrival), False when it does (an agent entering a range): IPA (3.19) needs the
    distinction, since tau' = 0 for exogenous events.
    """

    time: float
    kind: str
    target: int | None = None
    agent: int | None = None
    exogenous: bool = False
