"""Mission files: read, validate and write :class:`~models.spec.MissionSpec` records.

A mission is written by hand in TOML (a public contract, documented in
``docs/mission-format.md``) or built in Python from the dataclasses of :mod:`models.spec`.
Both routes go through one validator, which works on the plain-data form (the dict that TOML
parses to): :func:`mission_from_dict` checks and converts it, and :func:`validate` turns a
hand-built spec back into that form with :func:`mission_to_dict` and checks it the same way, so
every rule is written once. A problem is reported as a :class:`MissionError` naming the
offending value by the path a user sees in the file (``targets[2].collect_rate``), so bad input
never needs a traceback to be understood.
"""

from __future__ import annotations

import datetime
import difflib
import math
import numbers
import os
import re
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.motion import MAX_LOOP_LEGS, curve_shape, heading_points, loop_legs
from models.spec import (
    COLLECTION_OBJECTIVES,
    FOURIER_MAX_RATIO_TERM,
    MAX_HARMONICS,
    MAX_HEADINGS,
    MAX_SEQUENCE_ELLIPSES,
    AgentSpec,
    ArrivalSpec,
    BaseSpec,
    EllipseSequenceSpec,
    EllipseSpec,
    FourierSpec,
    HeadingsSpec,
    MissionSpec,
    MotionSpec,
    Point,
    TargetSpec,
    WaypointsSpec,
)

if TYPE_CHECKING:
    from models.mrcp_spec import MrcpMissionSpec

__all__ = [
    "MissionError", "mission_from_dict", "load_mission", "mission_to_dict", "dump_toml",
    "validate", "with_suffix", "MISSION_KINDS", "ARRIVAL_KINDS", "MOTION_KINDS",
    # the records, re-exported so a Python mission needs one import
    "MissionSpec", "BaseSpec", "TargetSpec", "AgentSpec", "ArrivalSpec",
    "WaypointsSpec", "EllipseSpec", "FourierSpec", "EllipseSequenceSpec", "HeadingsSpec",
]

MISSION_KINDS = ("harvesting", "collection", "mrcp")

_MISSION_KEYS = ("name", "kind", "horizon", "space", "q", "objective", "seed", "base", "targets",
                 "agents", "extra")
_BASE_KEYS = ("position", "range")
_TARGET_KEYS = ("position", "range", "collect_rate", "initial", "weight", "arrival")
_AGENT_KEYS = ("start", "speed", "deliver_rate", "motion")
_ARRIVAL_KEYS = {
    "constant": ("kind", "rate"),
    "poisson": ("kind", "rate", "size"),
    "piecewise-linear": ("kind", "mean", "period", "spread"),
}
_MOTION_KEYS = {
    "waypoints": ("kind", "points", "loop"),
    "ellipse": ("kind", "center", "axes", "orientation"),
    "ellipses": ("kind", "ellipses", "multiplier"),
    "fourier": ("kind", "frequency", "a", "b", "phase_x", "phase_y"),
    "headings": ("kind", "step", "headings"),
}
_ELLIPSE_KEYS = ("center", "axes", "orientation")
"""Keys of one ellipse of an ``ellipses`` motion."""
ARRIVAL_KINDS = tuple(_ARRIVAL_KEYS)
MOTION_KINDS = tuple(_MOTION_KEYS)

_CURVE_TOLERANCE = 1e-9
"""Curves are checked numerically: tolerance relative to the larger side of the space."""
_FOURIER_SAMPLES = 4096
"""Points of one period at which a Fourier curve is checked to stay inside the space."""
_RATIO_TOLERANCE = 1e-9
"""Relative tolerance of f_x / f_y = p / q."""
_MIN_RANGE = 1e-9
"""Ranges are at least this fraction of the space's larger side: a smaller one is numerically
zero against the positions (as an MRCP point target's capture radius is, :data:`models.mrcp.MIN_RADIUS`)."""
_MAX_RATE = 1e9
"""Collect and delivery rates are at most this: X_i = X_i(0) + int sigma - mu int p (4.5) carries
mu times the rounding of int p, so a larger mu leaves the queues and event times no precision."""
_MAX_AMOUNT = 1e30
"""Data amounts (initial queues, packet sizes) are at most this, so that the normalizer M_X
(Section 4.1.7, the data that can arrive) stays finite."""
_MAX_FACTOR = 1e30
"""Weights and penalty multipliers are at most this, so that J stays finite."""
_MAX_ANGLE = 1e6
"""Angles (radians) are at most this in magnitude: beyond, rounding loses the angle."""
_FREQUENCY_RANGE = (1e-6, 1e6)
"""A Fourier frequency lies in this range: outside it a lap is too long or too short to sample."""
_MAX_PACKETS = 1e6
"""Poisson packets expected over the horizon at most: each one is an event."""
_MAX_BREAKPOINTS = 1e7
"""Breakpoints of a piecewise-linear rate over the horizon at most: each is drawn at the start."""
_MAX_PERIOD = 1e30
"""A piecewise-linear rate's breakpoints are at most this far apart: further, its breakpoint
times overflow (and over any horizon the rate is constant to rounding)."""
_MAX_HORIZON = 1e7
"""The objective is integrated on Gauss-Legendre panels of at most 0.25 time units
(:data:`models.harvesting.QUAD_PANEL`): a longer horizon takes over 4e7 of them (hours)."""
_MIN_CROSSING = 1e-12
"""An agent takes at least this many time units to cross the space's larger side: a faster one
would have its event times lost to rounding (or overflow its velocity)."""
_MAX_CROSSING = 1e30
"""An agent takes at most this many time units to cross the space's larger side: a slower one
overflows its travel times (d / V)."""
_MAX_COORDINATE = 1e30
"""The space's coordinates are at most this in magnitude, so that the objective's normalizers
(Section 4.1.7: M_R grows like the fourth power of the sides) stay finite."""
_MIN_LEG_SPACINGS = 1e6
"""A ``headings`` leg is at least this many float spacings at the space's coordinates long: its
direction and duration, taken from its rounded vertices, are then exact to about 1e-6."""
MAX_NAME = 200
"""Characters of a mission's ``name`` at most: it titles the figures, and matplotlib stalls on a
very long title (100,000 characters took 30 s)."""
MAX_EXTRA_DEPTH = 50
"""Levels of nesting of the free-form ``[extra]`` table at most."""
MAX_AGENTS = 100
"""Agents of a mission at most (every kind)."""
MAX_TARGETS = 1000
"""Targets of a harvesting or collection mission at most (1000 targets, 10 agents: 5.5 s for T = 20)."""
MAX_PAIRS = 10_000
"""Target-agent pairs (M N) of a harvesting or collection mission at most: each event
re-examines the pairs, so the run time grows faster than M N (100 x 100: 19 s for T = 20 on a
loaded 2-core machine; 1000 x 100: over 5 minutes)."""

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_TOML_LOCATION = re.compile(r"\s*\(at line (\d+), column (\d+)\)\Z")


class MissionError(ValueError):
    """An invalid mission. ``field`` is the dotted path of the offending value as written in the
    file (``targets[2].collect_rate``, indices from 0; for unreadable files, the file and
    ``line:column``); ``str()`` is the single line ``"<field>: <problem>"``."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = " ".join(field.split())
        self.problem = " ".join(problem.split())
        super().__init__(f"{self.field}: {self.problem}")


# ----------------------------------------------------------------------------------------------
# Reading plain data


@dataclass(frozen=True)
class _Space:
    """The closed mission rectangle [xmin, xmax] x [ymin, ymax]."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @property
    def scale(self) -> float:
        return max(self.xmax - self.xmin, self.ymax - self.ymin)

    def contains(self, x: float, y: float, tolerance: float = 0.0) -> bool:
        return (self.xmin - tolerance <= x <= self.xmax + tolerance
                and self.ymin - tolerance <= y <= self.ymax + tolerance)

    def __str__(self) -> str:
        return f"[{self.xmin!r}, {self.xmax!r}] x [{self.ymin!r}, {self.ymax!r}]"


def _show(value: object) -> str:
    """A short one-line rendering of a user value for messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _key_path(where: str, key: object) -> str:
    name = key if isinstance(key, str) and _BARE_KEY.match(key) else _toml_string(str(key))
    return f"{where}.{name}" if where else name


def _table(value: object, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise MissionError(where, f"must be a table, got {_show(value)}")
    return value


def _fields(value: object, where: str, allowed: Sequence[str], context: str = "") -> dict[str, Any]:
    """A record's table with unknown keys rejected (typos are the commonest mistake) and, for
    missions written in Python, keys set to None treated as omitted."""
    table = {key: item for key, item in _table(value, where).items() if item is not None}
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise MissionError(_key_path(where, key),
                               f"unknown key{hint} (allowed{context}: {', '.join(allowed)})")
    return table


def _required(table: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise MissionError(_key_path(where, key), "is required but missing")
    return table[key]


def _choice(value: object, where: str, allowed: Sequence[str], what: str) -> str:
    if not isinstance(value, str):
        raise MissionError(where, f"must be a string, got {_show(value)}")
    if value not in allowed:
        close = difflib.get_close_matches(value, allowed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise MissionError(where, f"unknown {what} {value!r}{hint}; allowed: {', '.join(allowed)}")
    return value


def _array(value: object, where: str) -> list[Any]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise MissionError(where, f"must be an array, got {_show(value)}")
    return list(value)


def _number(value: object, where: str) -> float:
    """A finite real (ints accepted), stored as float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise MissionError(where, f"must be a number, got {_show(value)}")
    try:
        x = float(value)
    except OverflowError:  # an integer literal beyond the largest float (about 1.8e308)
        raise MissionError(where, "must be a finite number, got an integer too large for a "
                                  "float") from None
    if not math.isfinite(x):
        raise MissionError(where, f"must be a finite number, got {x!r}")
    return x


def _positive(value: object, where: str) -> float:
    x = _number(value, where)
    if not x > 0:
        raise MissionError(where, f"must be positive, got {x!r}")
    return x


def _nonnegative(value: object, where: str) -> float:
    x = _number(value, where)
    if x < 0:
        raise MissionError(where, f"must be >= 0, got {x!r}")
    return x


def _not_subnormal(value: float | tuple[float, ...], where: str) -> float | tuple[float, ...]:
    """``value`` (a scalar or one per agent) unless an entry is a rate or data amount below the
    smallest normal float: numerically zero, it makes the normalizer M_X (Section 4.1.7) so
    small that reciprocals in the objective and its gradient overflow (a NaN gradient)."""
    for field, x in _entries(value, where):
        if 0.0 < x < sys.float_info.min:
            raise MissionError(field, f"{x!r} is numerically zero (below {sys.float_info.min:.3g}, "
                                      "the smallest normal float)")
    return value


def _numbers(value: object, where: str) -> tuple[float, ...]:
    return tuple(_number(item, f"{where}[{k}]") for k, item in enumerate(_array(value, where)))


def _pair(value: object, where: str) -> Point:
    items = _array(value, where)
    if len(items) != 2:
        raise MissionError(where, f"must be a pair [x, y], got {len(items)} values")
    return (_number(items[0], f"{where}[0]"), _number(items[1], f"{where}[1]"))


def _positive_pair(value: object, where: str) -> Point:
    x, y = _pair(value, where)
    _positive(x, f"{where}[0]")
    _positive(y, f"{where}[1]")
    return (x, y)


def _inside(value: object, where: str, space: _Space) -> Point:
    point = _pair(value, where)
    if not space.contains(*point):
        raise MissionError(where, f"{_fmt(point)} is outside the space {space}")
    return point


def _per_agent(value: object, where: str, n_agents: int) -> float | tuple[float, ...]:
    """A positive scalar shared by all agents, or one positive value per agent (r_ij, mu_ij)."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        return _positive(value, where)
    items = _array(value, where)
    if len(items) != n_agents:
        raise MissionError(where, f"needs one value per agent ({n_agents}), got {len(items)}")
    return tuple(_positive(item, f"{where}[{j}]") for j, item in enumerate(items))


def _bounded(value: float | tuple[float, ...], where: str, low: float, high: float,
             why: str) -> float | tuple[float, ...]:
    """``value`` (a scalar or one value per agent, as :func:`_per_agent` returns) if every entry
    is in [low, high], else a MissionError naming the entry and ``why``."""
    for field, x in _entries(value, where):
        if not low <= x <= high:
            raise MissionError(field, f"{x!r} is outside [{low:.6g}, {high:.6g}]: {why}")
    return value


def _entries(value: float | tuple[float, ...], where: str) -> list[tuple[str, float]]:
    """(field, entry) of a scalar, or of each entry of a per-agent value (``where[j]``)."""
    if isinstance(value, tuple):
        return [(f"{where}[{j}]", x) for j, x in enumerate(value)]
    return [(where, value)]


def _range(value: object, where: str, n_agents: int, space: _Space) -> float | tuple[float, ...]:
    return _bounded(_per_agent(value, where, n_agents), where, _MIN_RANGE * space.scale, _MAX_COORDINATE,
                    f"a range under {_MIN_RANGE:g} of the space's larger side is numerically zero, "
                    f"one over {_MAX_COORDINATE:g} overflows its square in the crossing times")


def _rate(value: float | tuple[float, ...], where: str) -> float | tuple[float, ...]:
    return _not_subnormal(_bounded(value, where, 0.0, _MAX_RATE, "a faster rate leaves the queues "
                                   "(4.5)-(4.9) no numerical precision"), where)


def _speed(value: object, where: str, space: _Space) -> float:
    return _bounded(_positive(value, where), where, space.scale / _MAX_CROSSING, space.scale / _MIN_CROSSING,
                    f"it would cross the space in under {_MIN_CROSSING:g} time units, where event "
                    f"times are lost to rounding, or over {_MAX_CROSSING:g}, which overflows the "
                    f"travel times")


def _fmt(point: Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(c):.10g}" for c in point) + "]"


def _tables(value: object, where: str) -> list[Any]:
    items = _array(value, where)
    if not items:
        raise MissionError(where, "needs at least one entry")
    return items


def _at_most(items: list[Any], where: str, most: int) -> list[Any]:
    """``items`` if there are at most ``most`` (a size the runs handle in reasonable time and
    memory: docs/mission-format.md, "Numerical limits")."""
    if len(items) > most:
        raise MissionError(where, f"{len(items)} entries, more than {most}: the run would not "
                                  "end in reasonable time or memory")
    return items


def _extra(value: object) -> dict[str, Any]:
    """The free-form ``[extra]`` table, nested at most :data:`MAX_EXTRA_DEPTH` levels (deeper,
    writing it back by :func:`dump_toml` would exhaust the recursion limit)."""
    extra = dict(_table(value, "extra"))
    level, depth = list(extra.values()), 1
    while level:
        if depth > MAX_EXTRA_DEPTH:
            raise MissionError("extra", f"nested more than {MAX_EXTRA_DEPTH} levels deep")
        level = [item for v in level if isinstance(v, (dict, list))
                 for item in (v.values() if isinstance(v, dict) else v)]
        depth += 1
    return extra


def with_suffix(name: str, suffix: str) -> str:
    """``name + suffix``, ``name`` cut so that the result has at most :data:`MAX_NAME`
    characters: the label of a mission derived from another (``" parked at the base"``)."""
    return name[: max(MAX_NAME - len(suffix), 0)] + suffix[:MAX_NAME]


def _name(table: Mapping[str, Any]) -> str:
    """The mission's optional label: a string of at most :data:`MAX_NAME` characters (it titles
    the figures, which a very long one stalls)."""
    name = table.get("name", "")
    if not isinstance(name, str):
        raise MissionError("name", f"must be a string, got {_show(name)}")
    if len(name) > MAX_NAME:
        raise MissionError("name", f"{len(name)} characters, more than {MAX_NAME}")
    return name


def _space(value: object) -> _Space:
    items = _array(value, "space")
    if len(items) != 2:
        raise MissionError("space",
                           f"must be [[xmin, xmax], [ymin, ymax]], got {len(items)} values")
    (xmin, xmax), (ymin, ymax) = _pair(items[0], "space[0]"), _pair(items[1], "space[1]")
    for k, (low, high) in enumerate(((xmin, xmax), (ymin, ymax))):
        if not low < high:
            raise MissionError(f"space[{k}]", f"needs min < max, got [{low!r}, {high!r}]")
        _bounded((low, high), f"space[{k}]", -_MAX_COORDINATE, _MAX_COORDINATE,
                 "the objective's normalizers would overflow (rescale the units)")
    return _Space(xmin, xmax, ymin, ymax)


def _seed(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise MissionError("seed", f"must be an integer, got {_show(value)}")
    if value < 0:
        raise MissionError("seed", f"must be >= 0, got {value}")
    return int(value)


def _base(value: object, space: _Space, n_agents: int) -> BaseSpec:
    table = _fields(value, "base", _BASE_KEYS)
    return BaseSpec(position=_inside(_required(table, "position", "base"), "base.position", space),
                    range=_range(_required(table, "range", "base"), "base.range", n_agents, space))


def _arrival(value: object, where: str, horizon: float) -> ArrivalSpec:
    kind = _choice(_required(_table(value, where), "kind", where), f"{where}.kind", ARRIVAL_KINDS,
                   "arrival kind")
    table = _fields(value, where, _ARRIVAL_KEYS[kind], f" for kind {kind!r}")
    if kind != "piecewise-linear":
        rate = _rate(_nonnegative(_required(table, "rate", where), f"{where}.rate"), f"{where}.rate")
        if kind == "constant":
            return ArrivalSpec(kind, rate=rate)
        _bounded(rate, f"{where}.rate", 0.0, _MAX_PACKETS / horizon,
                 f"more than {_MAX_PACKETS:.0e} packets expected over the horizon {horizon!r} "
                 f"(each one is an event)")
        size = _not_subnormal(_bounded(_positive(table.get("size", 1.0), f"{where}.size"),
                                       f"{where}.size", 0.0, _MAX_AMOUNT,
                                       "the normalizer M_X (Section 4.1.7) would overflow"), f"{where}.size")
        return ArrivalSpec(kind, rate=rate, size=size)
    mean = _rate(_nonnegative(_required(table, "mean", where), f"{where}.mean"), f"{where}.mean")
    spread = None
    if "spread" in table:
        spread = _nonnegative(table["spread"], f"{where}.spread")
        if spread > mean:
            raise MissionError(f"{where}.spread",
                               f"must be <= mean ({mean!r}) so the rate stays >= 0, got {spread!r}")
    period = _bounded(_positive(table.get("period", 1.0), f"{where}.period"), f"{where}.period",
                      horizon / _MAX_BREAKPOINTS, _MAX_PERIOD,
                      f"a shorter period gives more than {_MAX_BREAKPOINTS:.0e} breakpoints of the "
                      f"rate over the horizon {horizon!r}, a longer one overflows their times")
    return ArrivalSpec(kind, mean=mean, period=period, spread=spread)


def _target(value: object, where: str, space: _Space, n_agents: int, horizon: float) -> TargetSpec:
    table = _fields(value, where, _TARGET_KEYS)
    return TargetSpec(
        position=_inside(_required(table, "position", where), f"{where}.position", space),
        range=_range(_required(table, "range", where), f"{where}.range", n_agents, space),
        collect_rate=_rate(_per_agent(_required(table, "collect_rate", where), f"{where}.collect_rate",
                                      n_agents), f"{where}.collect_rate"),
        arrival=_arrival(_required(table, "arrival", where), f"{where}.arrival", horizon),
        initial=_not_subnormal(_bounded(_nonnegative(table.get("initial", 0.0), f"{where}.initial"),
                                        f"{where}.initial", 0.0, _MAX_AMOUNT,
                                        "the normalizer M_X (Section 4.1.7) would overflow"),
                               f"{where}.initial"),
        weight=_bounded(_positive(table.get("weight", 1.0), f"{where}.weight"), f"{where}.weight",
                        0.0, _MAX_FACTOR, "J would overflow"),
    )


def _check_a5(targets: Sequence[TargetSpec], base: BaseSpec, n_agents: int) -> None:
    """Assumption A5 (Section 4.1.1): ||w_i - w_B|| > r_ij + r_Bj, so no agent is ever in range
    of a target and of the base at once (p_ij p_Bj = 0 in (4.7))."""
    for i, target in enumerate(targets):
        distance = math.dist(target.position, base.position)
        for j in range(n_agents):
            reach = target.range_for(j) + base.range_for(j)
            if not distance > reach:
                raise MissionError(
                    f"targets[{i}].range",
                    f"assumption A5 violated for agent {j}: distance to the base {distance:.10g} "
                    f"must exceed r_ij + r_Bj = {reach:.10g} (an agent may not be in range of a "
                    f"target and of the base at once)")


def _motion(value: object, where: str, space: _Space) -> MotionSpec:
    kind = _choice(_required(_table(value, where), "kind", where), f"{where}.kind", MOTION_KINDS,
                   "motion kind")
    table = _fields(value, where, _MOTION_KEYS[kind], f" for kind {kind!r}")
    if kind == "waypoints":
        points = _array(_required(table, "points", where), f"{where}.points")
        if not points:
            raise MissionError(f"{where}.points", "needs at least one point")
        loop = table.get("loop", False)
        if not isinstance(loop, bool):
            raise MissionError(f"{where}.loop", f"must be true or false, got {_show(loop)}")
        return WaypointsSpec(
            points=tuple(_inside(p, f"{where}.points[{k}]", space) for k, p in enumerate(points)),
            loop=loop)
    if kind == "ellipse":
        return _ellipse(table, where, space)
    if kind == "headings":
        step = _positive(_required(table, "step", where), f"{where}.step")
        headings = _numbers(_required(table, "headings", where), f"{where}.headings")
        if not headings:
            raise MissionError(f"{where}.headings", "needs at least one heading")
        if len(headings) > MAX_HEADINGS:
            raise MissionError(f"{where}.headings", f"{len(headings)} headings, more than "
                                                    f"{MAX_HEADINGS}: each is a leg and a parameter")
        for k, theta in enumerate(headings):
            _bounded(theta, f"{where}.headings[{k}]", -_MAX_ANGLE, _MAX_ANGLE, "rounding would lose the angle")
        return HeadingsSpec(step, headings)
    if kind == "ellipses":
        items = _tables(_required(table, "ellipses", where), f"{where}.ellipses")
        if len(items) > MAX_SEQUENCE_ELLIPSES:
            raise MissionError(f"{where}.ellipses", f"{len(items)} ellipses, more than "
                                                    f"{MAX_SEQUENCE_ELLIPSES}: each adds its lap tables")
        ellipses = tuple(_ellipse(_fields(item, f"{where}.ellipses[{k}]", _ELLIPSE_KEYS),
                                  f"{where}.ellipses[{k}]", space) for k, item in enumerate(items))
        multiplier = _bounded(_nonnegative(table.get("multiplier", 1.0), f"{where}.multiplier"),
                              f"{where}.multiplier", 0.0, _MAX_FACTOR, "J would overflow")
        return EllipseSequenceSpec(ellipses, multiplier)
    frequency = _positive_pair(_required(table, "frequency", where), f"{where}.frequency")
    _bounded(frequency, f"{where}.frequency", *_FREQUENCY_RANGE,
             "a lap would be too long or too short to sample")
    ratio = _check_closes(frequency, f"{where}.frequency")
    series = {key: _numbers(_required(table, key, where), f"{where}.{key}")
              for key in ("a", "b", "phase_x", "phase_y")}
    for amplitudes, phases in (("a", "phase_x"), ("b", "phase_y")):
        if not series[amplitudes]:
            raise MissionError(f"{where}.{amplitudes}", "needs at least one amplitude")
        if len(series[amplitudes]) > MAX_HARMONICS:
            raise MissionError(f"{where}.{amplitudes}", f"{len(series[amplitudes])} harmonics, more "
                                                        f"than {MAX_HARMONICS}: the lap tables grow with them")
        if len(series[phases]) != len(series[amplitudes]):
            raise MissionError(f"{where}.{phases}",
                               f"needs one phase per amplitude in {amplitudes} "
                               f"({len(series[amplitudes])}), got {len(series[phases])}")
    for amplitudes, term in (("a", ratio.numerator), ("b", ratio.denominator)):
        if len(series[amplitudes]) * term > MAX_HARMONICS:  # a lap's highest harmonic
            raise MissionError(f"{where}.{amplitudes}",
                               f"{len(series[amplitudes])} harmonics of a frequency {term} times "
                               f"the lap's (f_x / f_y = {ratio}) reach harmonic "
                               f"{len(series[amplitudes]) * term} of the lap, more than "
                               f"{MAX_HARMONICS}: the lap tables and root solves grow with it")
    if max(abs(x) for x in series["a"] + series["b"]) < _MIN_RANGE * space.scale:
        raise MissionError(where, f"has numerically zero length (every amplitude in a and b is "
                                  f"under {_MIN_RANGE:g} of the space's larger side): a curve flown "
                                  f"at constant speed needs one")
    return FourierSpec(frequency=frequency, **series)


def _ellipse(table: Mapping[str, Any], where: str, space: _Space) -> EllipseSpec:
    """An ellipse (4.72) from its table: center, axes (positive, not numerically zero against
    the space: at an axis' end the curve's speed |x_rho| is the other axis), orientation
    (default 0)."""
    axes = _positive_pair(_required(table, "axes", where), f"{where}.axes")
    _bounded(axes, f"{where}.axes", _MIN_RANGE * space.scale, math.inf,
             f"an axis under {_MIN_RANGE:g} of the space's larger side is numerically zero")
    return EllipseSpec(center=_pair(_required(table, "center", where), f"{where}.center"), axes=axes,
                       orientation=_bounded(_number(table.get("orientation", 0.0), f"{where}.orientation"),
                                            f"{where}.orientation", -_MAX_ANGLE, _MAX_ANGLE,
                                            "rounding would lose the angle"))


def _check_closes(frequency: Point, where: str) -> Fraction:
    """f_x / f_y must be p / q with small integers, else (4.77) is not a closed curve; returns
    p / q."""
    ratio = frequency[0] / frequency[1]
    nearest = Fraction(ratio).limit_denominator(FOURIER_MAX_RATIO_TERM)
    if (nearest.numerator > FOURIER_MAX_RATIO_TERM
            or abs(float(nearest) - ratio) > _RATIO_TOLERANCE * ratio):
        raise MissionError(where, f"f_x / f_y = {ratio!r} is not a ratio p / q of integers "
                                  f"p, q <= {FOURIER_MAX_RATIO_TERM}, so the curve does not close")
    return nearest


def _check_curve_inside(motion: EllipseSpec | FourierSpec | EllipseSequenceSpec, anchor: Point,
                        where: str, space: _Space) -> float:
    """A closed curve must stay in the space: the ellipse by its exact extents, the Fourier
    curve at _FOURIER_SAMPLES points of one period; an ellipse sequence ellipse by ellipse (its
    legs join points of the space to the base, so the convex space holds them). Returns the
    curve's larger extent, width or height (summed over a sequence's ellipses): a lap is at
    least twice as long."""
    if isinstance(motion, EllipseSequenceSpec):
        return sum(_check_curve_inside(ellipse, anchor, f"{where}.ellipses[{k}]", space)
                   for k, ellipse in enumerate(motion.ellipses))
    tolerance = _CURVE_TOLERANCE * space.scale
    if isinstance(motion, EllipseSpec):
        (A, B), (a, b), phi = motion.center, motion.axes, motion.orientation
        half_x = math.hypot(a * math.cos(phi), b * math.sin(phi))
        half_y = math.hypot(a * math.sin(phi), b * math.cos(phi))
        if not (space.contains(A - half_x, B - half_y, tolerance)
                and space.contains(A + half_x, B + half_y, tolerance)):
            raise MissionError(where, f"leaves the space {space}: the ellipse spans "
                                      f"x in {_fmt((A - half_x, A + half_x))}, "
                                      f"y in {_fmt((B - half_y, B + half_y))}")
        return 2.0 * max(half_x, half_y)
    curve = curve_shape(motion, anchor)
    rho = np.arange(_FOURIER_SAMPLES) * (curve.period / _FOURIER_SAMPLES)
    x, y = curve.point(rho).T
    outside = ((x < space.xmin - tolerance) | (x > space.xmax + tolerance)
               | (y < space.ymin - tolerance) | (y > space.ymax + tolerance))
    if outside.any():
        k = int(np.argmax(outside))
        raise MissionError(where, f"leaves the space {space}: reaches {_fmt((x[k], y[k]))} "
                                  f"at rho = {rho[k]:.10g}")
    return float(max(np.ptp(x), np.ptp(y)))


HEADING_LEG_RULE = (f"{_MIN_RANGE:g} of the space's larger side, or {_MIN_LEG_SPACINGS:g} times the "
                    "rounding of its coordinates")
"""What :func:`shortest_heading_leg` bounds, in words, for error messages."""


def shortest_heading_leg(space: tuple[Point, Point]) -> float:
    """The shortest leg a ``headings`` motion may fly in ``space`` ((x0, x1), (y0, y1)): a
    shorter one is numerically zero (:data:`HEADING_LEG_RULE`)."""
    (x0, x1), (y0, y1) = space
    coordinate = max(abs(x0), abs(x1), abs(y0), abs(y1))
    return max(_MIN_RANGE * max(x1 - x0, y1 - y0), _MIN_LEG_SPACINGS * float(np.spacing(coordinate)))


def _check_heading_path(start: Point | None, motion: HeadingsSpec, speed: float, where: str, kind: str,
                   space: _Space, base: BaseSpec | None) -> Point:
    """The start of a ``headings`` motion (default: the base of a harvesting mission), checked
    with the path: every leg longer than rounding, every vertex in the space (the legs between
    them then are too: the space is convex)."""
    if start is None:
        if kind != "harvesting" or base is None:
            raise MissionError(f"{where}.start", "is required for a headings motion in a collection mission")
        start = base.position
    shortest = shortest_heading_leg(((space.xmin, space.xmax), (space.ymin, space.ymax)))
    if speed * motion.step < shortest:
        raise MissionError(f"{where}.motion.step", f"{motion.step!r} at speed {speed!r} flies legs under "
                                                   f"{shortest:.3g} ({HEADING_LEG_RULE}): numerically zero")
    points = heading_points(start, speed, motion)
    tolerance = _CURVE_TOLERANCE * space.scale
    for k, (x, y) in enumerate(points[1:]):
        if not space.contains(float(x), float(y), tolerance):
            raise MissionError(f"{where}.motion.headings[{k}]",
                               f"leaves the space {space}: leg {k} ends at {_fmt((x, y))}")
    return start


def _agent(value: object, where: str, kind: str, space: _Space, base: BaseSpec | None,
           horizon: float) -> AgentSpec:
    table = _fields(value, where, _AGENT_KEYS)
    start = _inside(table["start"], f"{where}.start", space) if "start" in table else None
    speed = _speed(table.get("speed", 1.0), f"{where}.speed", space)
    if kind == "harvesting":
        deliver_rate = _positive(_required(table, "deliver_rate", where), f"{where}.deliver_rate")
    else:
        deliver_rate = _nonnegative(table.get("deliver_rate", 0.0), f"{where}.deliver_rate")
    _rate(deliver_rate, f"{where}.deliver_rate")
    motion = _motion(_required(table, "motion", where), f"{where}.motion", space)
    if isinstance(motion, HeadingsSpec):
        return AgentSpec(_check_heading_path(start, motion, speed, where, kind, space, base), speed,
                         motion, deliver_rate)
    # Loops and closed curves are laid out leg by leg, lap by lap, up to the horizon: too many
    # of them is an error, not a hang (a loop of length 0 stays put).
    if isinstance(motion, WaypointsSpec):
        legs = loop_legs(motion.points, speed, horizon) if motion.loop else 0.0
        if legs > MAX_LOOP_LEGS:
            raise MissionError(f"{where}.motion.points", f"the loop is so short that flying it "
                                                         f"until the horizon takes {legs:.3g} "
                                                         f"legs, more than {MAX_LOOP_LEGS} legs")
        # A start away from points[0] is allowed: the agent first flies start -> points[0].
        return AgentSpec(start if start is not None else motion.points[0], speed, motion,
                         deliver_rate)
    if isinstance(motion, (FourierSpec, EllipseSequenceSpec)):
        # (4.78) anchors the curve's rho = 0 point, and an ellipse sequence starts and switches
        # (Section 4.3): at the base, or at the start (collection).
        anchor = base.position if kind == "harvesting" and base is not None else start
        if anchor is None:
            raise MissionError(f"{where}.start", f"is required for a {motion.kind} motion in a "
                                                 "collection mission: it anchors the curve (4.78)")
        origin, origin_name = anchor, f"the base, where the {motion.kind} motion is anchored"
    else:
        x0, y0 = curve_shape(motion, (0.0, 0.0)).point(0.0)
        origin, origin_name = (float(x0), float(y0)), "(A + a cos phi, B + a sin phi) by (4.72)"
    extent = _check_curve_inside(motion, origin, f"{where}.motion", space)
    laps = horizon * speed / (2.0 * extent) if extent > 0.0 else 0.0
    if laps > MAX_LOOP_LEGS:
        raise MissionError(f"{where}.motion", f"flying the curve until the horizon at speed "
                                              f"{speed!r} takes at least {laps:.3g} laps, more "
                                              f"than {MAX_LOOP_LEGS}")
    if start is None:
        start = origin
    elif math.dist(start, origin) > _CURVE_TOLERANCE * space.scale:
        raise MissionError(f"{where}.start", f"{_fmt(start)} is not the curve's point at rho = 0, "
                                             f"{_fmt(origin)} ({origin_name})")
    return AgentSpec(start, speed, motion, deliver_rate)


def mission_from_dict(data: Mapping[str, Any]) -> MissionSpec | MrcpMissionSpec:
    """Check plain mission data (parsed TOML, or the same structure written in Python) and
    convert it to a :class:`MissionSpec`: ints become floats, arrays become tuples, defaults
    are filled in, curve starts are derived. Raises :class:`MissionError` at the first problem.
    The format is specified in ``docs/mission-format.md``."""
    kind = _choice(_required(_table(data, "mission"), "kind", ""), "kind", MISSION_KINDS,
                   "mission kind")
    if kind == "mrcp":
        from models.mrcp_spec import mrcp_from_dict  # it builds on this module's helpers

        return mrcp_from_dict(data)
    table = _fields(_table(data, "mission"), "", _MISSION_KEYS)
    name = _name(table)
    horizon = _bounded(_positive(_required(table, "horizon", ""), "horizon"), "horizon", 0.0,
                       _MAX_HORIZON, "the objective's rule has a panel every 0.25 time units, so "
                       "the run would not end in reasonable time (use a larger time unit)")
    space = _space(_required(table, "space", ""))
    q = _number(table.get("q", 0.5), "q")
    if not 0.0 <= q <= 1.0:
        raise MissionError("q", f"must be in [0, 1], got {q!r}")
    objective = _objective(table, kind)
    seed = _seed(table["seed"]) if "seed" in table else None
    agent_tables = _at_most(_tables(_required(table, "agents", ""), "agents"), "agents", MAX_AGENTS)
    target_tables = _at_most(_tables(_required(table, "targets", ""), "targets"), "targets",
                             MAX_TARGETS)
    n_agents = len(agent_tables)
    if n_agents * len(target_tables) > MAX_PAIRS:
        raise MissionError("agents", f"{n_agents} agents and {len(target_tables)} targets make "
                                     f"more than {MAX_PAIRS} target-agent pairs, which every event "
                                     "re-examines: the run would not end in reasonable time")
    base = _base(table["base"], space, n_agents) if "base" in table else None
    if base is None and kind == "harvesting":
        raise MissionError("base", "is required for a harvesting mission (agents deliver to it)")
    targets = tuple(_target(item, f"targets[{i}]", space, n_agents, horizon)
                    for i, item in enumerate(target_tables))
    if kind == "harvesting" and base is not None:
        _check_a5(targets, base, n_agents)
    agents = tuple(_agent(item, f"agents[{j}]", kind, space, base, horizon)
                   for j, item in enumerate(agent_tables))
    crossing = space.scale / max(agent.speed for agent in agents)
    _bounded(horizon, "horizon", _MIN_RANGE * crossing, math.inf,
             f"a horizon under {_MIN_RANGE:g} of the time the fastest agent takes to cross the "
             f"space ({crossing:.3g}) is numerically zero")
    arriving = horizon * sum(t.arrival.mean_rate for t in targets) + sum(t.initial for t in targets)
    if 0.0 < horizon * arriving < sys.float_info.min:  # T M_X (Section 4.1.7) divides the objective
        raise MissionError("targets", f"the data that can arrive over the horizon ({arriving!r}) "
                                      "is numerically zero: the normalizer M_X would overflow J")
    extra = _extra(table.get("extra", {}))
    return MissionSpec(kind=kind, horizon=horizon,
                       space=((space.xmin, space.xmax), (space.ymin, space.ymax)),
                       targets=targets, agents=agents, base=base, q=q, objective=objective,
                       name=name, seed=seed, extra=extra)


def _objective(table: Mapping[str, Any], kind: str) -> str:
    """The collection objective, P3.1 ((3.25), over Theta (3.42)) or P3.2
    ((3.58), over Theta (3.59)); a harvesting mission always
    optimizes P4.2, so the key is an error there."""
    if "objective" not in table:
        return MissionSpec.objective
    if kind != "collection":
        raise MissionError("objective", f"applies only to collection missions, not {kind!r} "
                                        "(which always score P4.2)")
    return _choice(table["objective"], "objective", COLLECTION_OBJECTIVES, "objective")


def load_mission(path: str | os.PathLike[str]) -> MissionSpec | MrcpMissionSpec:
    """Read and validate a TOML mission file. ``name`` defaults to the file's stem. Unreadable
    files and TOML syntax errors raise :class:`MissionError` too (field: the file, with
    ``:line:column`` when the TOML decoder gives one). A UTF-8 byte-order mark is skipped."""
    if not os.fspath(path):
        raise MissionError("MISSION.toml", "the path is empty")
    file = Path(path)
    try:
        if file.exists() and not file.is_file():  # a folder, or a pipe that would block the read
            raise MissionError(str(file), "not a file")
        text = file.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise MissionError(str(file), "no such file") from None
    except OSError as exc:
        raise MissionError(str(file), f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise MissionError(str(file),
                           f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        location = _TOML_LOCATION.search(message)
        if location is None:
            raise MissionError(str(file), f"invalid TOML: {message}") from None
        raise MissionError(f"{file}:{location[1]}:{location[2]}",
                           f"invalid TOML: {message[:location.start()]}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise MissionError(str(file), "invalid TOML: arrays or tables nested too deeply") from None
    # a file name's undecodable bytes (os.fsdecode keeps them as surrogates, which JSON and
    # the plots' text cannot hold) become U+FFFD in the name
    data.setdefault("name", os.fsencode(file.stem).decode("utf-8", "replace")[:MAX_NAME])
    return mission_from_dict(data)


def validate(spec: MissionSpec | MrcpMissionSpec) -> MissionSpec | MrcpMissionSpec:
    """Run the file checks on a spec built in Python; return it normalized (ints as floats,
    sequences as tuples, curve starts filled in). Raises :class:`MissionError`."""
    return mission_from_dict(mission_to_dict(spec))


# ----------------------------------------------------------------------------------------------
# Writing plain data and TOML


def _plain(value: Any) -> Any:
    """Tuples and arrays to lists, recursively: the shapes TOML parses to."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value


def _record(value: object, cls: type, where: str) -> Any:
    if not isinstance(value, cls):
        raise MissionError(where, f"must be a {cls.__name__}, got {type(value).__name__}")
    return value


def _records(values: object, convert: Callable[[object, str], dict[str, Any]],
             where: str) -> object:
    """A sequence of records as a list of tables; anything else is left for the parser to
    reject with its own message."""
    if not isinstance(values, (list, tuple)):
        return values
    return [convert(value, f"{where}[{k}]") for k, value in enumerate(values)]


def _arrival_to_dict(arrival: object, where: str) -> dict[str, Any]:
    """The keys its kind uses, plus any other field that differs from its default (the parser
    then names it, instead of it being dropped silently)."""
    arrival = _record(arrival, ArrivalSpec, where)
    used = _ARRIVAL_KEYS.get(arrival.kind, ("kind",))
    out: dict[str, Any] = {}
    for f in fields(ArrivalSpec):
        value = getattr(arrival, f.name)
        if value is not None and (f.name in used or value != f.default):
            out[f.name] = value
    return out


def _ellipse_to_dict(ellipse: object, where: str) -> dict[str, Any]:
    ellipse = _record(ellipse, EllipseSpec, where)
    return {"center": _plain(ellipse.center), "axes": _plain(ellipse.axes),
            "orientation": ellipse.orientation}


def _motion_to_dict(motion: object, where: str) -> dict[str, Any]:
    if isinstance(motion, WaypointsSpec):
        return {"kind": motion.kind, "points": _plain(motion.points), "loop": motion.loop}
    if isinstance(motion, EllipseSpec):
        return {"kind": motion.kind, **_ellipse_to_dict(motion, where)}
    if isinstance(motion, FourierSpec):
        return {"kind": motion.kind, "frequency": _plain(motion.frequency), "a": _plain(motion.a),
                "b": _plain(motion.b), "phase_x": _plain(motion.phase_x),
                "phase_y": _plain(motion.phase_y)}
    if isinstance(motion, EllipseSequenceSpec):
        return {"kind": motion.kind,
                "ellipses": _records(motion.ellipses, _ellipse_to_dict, f"{where}.ellipses"),
                "multiplier": motion.multiplier}
    if isinstance(motion, HeadingsSpec):
        return {"kind": motion.kind, "step": motion.step, "headings": _plain(motion.headings)}
    raise MissionError(where, f"must be a WaypointsSpec, EllipseSpec, FourierSpec, "
                              f"EllipseSequenceSpec or HeadingsSpec, got {type(motion).__name__}")


def _target_to_dict(target: object, where: str) -> dict[str, Any]:
    target = _record(target, TargetSpec, where)
    return {"position": _plain(target.position), "range": _plain(target.range),
            "collect_rate": _plain(target.collect_rate), "initial": target.initial,
            "weight": target.weight,
            "arrival": _arrival_to_dict(target.arrival, f"{where}.arrival")}


def _agent_to_dict(agent: object, where: str) -> dict[str, Any]:
    agent = _record(agent, AgentSpec, where)
    return {"start": _plain(agent.start), "speed": agent.speed, "deliver_rate": agent.deliver_rate,
            "motion": _motion_to_dict(agent.motion, f"{where}.motion")}


def mission_to_dict(spec: MissionSpec | MrcpMissionSpec) -> dict[str, Any]:
    """The plain-data form of ``spec`` (lists, floats, tables), the inverse of
    :func:`mission_from_dict`. Every field is written explicitly, except ``name`` when empty and
    fields that are None. Raises :class:`MissionError` if a record has the wrong type."""
    if getattr(spec, "kind", None) == "mrcp":
        from models.mrcp_spec import mrcp_to_dict

        return mrcp_to_dict(spec)
    spec = _record(spec, MissionSpec, "mission")
    out: dict[str, Any] = {}
    if spec.name != "":
        out["name"] = spec.name
    out.update(kind=spec.kind, horizon=spec.horizon, space=_plain(spec.space), q=spec.q)
    if spec.kind == "collection" or spec.objective != MissionSpec.objective:
        out["objective"] = spec.objective  # elsewhere written only to be named as an error
    if spec.seed is not None:
        out["seed"] = spec.seed
    if spec.base is not None:
        base = _record(spec.base, BaseSpec, "base")
        out["base"] = {"position": _plain(base.position), "range": _plain(base.range)}
    out["targets"] = _records(spec.targets, _target_to_dict, "targets")
    out["agents"] = _records(spec.agents, _agent_to_dict, "agents")
    if spec.extra:
        out["extra"] = spec.extra
    return out


_STRING_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
                   "\r": "\\r"}


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for char in text:
        if char in _STRING_ESCAPES:
            out.append(_STRING_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    """One TOML value on one line; floats by ``repr`` (exact round trip; nan/inf are spelled the
    same in TOML), tables inline."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, Mapping):
        body = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + body + " }" if body else "{}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(item) for item in _plain(value)) + "]"
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    raise TypeError(f"cannot write a {type(value).__name__} as TOML: {_show(value)}")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def dump_toml(spec: MissionSpec | MrcpMissionSpec) -> str:
    """The mission as a TOML document that :func:`load_mission` reads back to an equal spec:
    top-level values, then ``[base]``, ``[[targets]]``, ``[[agents]]`` and ``[extra]``, with
    ``arrival`` and ``motion`` as inline tables. The spec is written as is, not validated."""
    document = mission_to_dict(spec)
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in document.items()
             if not isinstance(v, Mapping) and not _is_table_array(v)]
    for key, value in document.items():
        if isinstance(value, Mapping):
            sections = [(f"[{_toml_key(key)}]", value)]
        elif _is_table_array(value):
            sections = [(f"[[{_toml_key(key)}]]", item) for item in value]
        else:
            continue
        for header, table in sections:
            lines += ["", header] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"
