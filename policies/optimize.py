"""Gradient descent on the trajectory parameters Theta with IPA gradients (thesis (4.38)).

``optimize(mission)`` iterates

    Theta_{l+1} = Project(Theta_l - nu_l * L * grad_l / |grad_l|),   nu_l = nu_0 / (1 + l / decay)

where ``grad_l`` is the IPA estimate of dJ/dTheta on the sample path of iteration ``l``
(:func:`policies.ipa.simulate_with_gradient`) and ``L`` is the larger side of the mission
space: the gradient is normalized, so the first move has length ``nu_0 * L`` in Theta (lengths
and angles alike) whatever the gradient's scale, and later moves shrink like ``1 / l``
(``sum nu_l`` diverges, ``sum nu_l^2`` does not; the usual stochastic-approximation
conditions).

``Project`` keeps every iterate feasible: ellipse semi-axes are clipped to at least
``min_axis * L`` (default 0.01 L: thinner ellipses gain little and make the IPA
quadrature of dJ3 along the curve much slower); then the step is halved (backtracking, up to ``max_backtracks`` times) until
:func:`models.mission.validate` accepts the new mission (curves inside the space, and every
other file check). If no fraction of the step is valid, Theta stays where it is and the run
stops (``stopped = "no feasible step"``).

By default iterates move along the gradient whether or not J improved, as (4.38) does. With
``reject`` (deterministic inflow only) an iterate whose J is not below the best so far is
rejected: the next move starts from the best iterate again with half the step, and an
improving iterate doubles the step back (up to the schedule). With stochastic arrivals J of
one sample path is noisy and iterates always move on. The result is the *best evaluated
iterate* (lowest J on its own sample path). Stopping rule: ``iterations`` evaluations, or the
best J improved by less than ``tol`` (relative) over the last ``window`` iterations. With
stochastic arrivals (Poisson or random
piecewise-linear inflow) iteration ``l`` uses seed ``base_seed + l`` (a fresh sample path,
common random numbers for nothing); with deterministic inflow every iteration uses
``base_seed``.

The family ``ellipses`` flies E_j ellipses per agent in sequence (Section 4.3) with the
penalty M_C C_j (4.74)-(4.75) in J (its gradient comes with the IPA gradient);
:func:`search_ellipses` is the search over E_j of Section 4.3, per agent: give each agent one
more ellipse in turn, keep it when J improves, stop once E_j + 1 is no better than E_j for
every agent. See ``docs/optimize.md``.

The family ``headings`` is the thesis's TPBVP (Section 4.2) as it solves it numerically: time
cut into K steps, u_j = 1 (the minimum of (4.30)), one heading per agent and step, descended
with the costates' gradient dH/dtheta_j (here the adjoint IPA gradient, the same backward
sweep); :func:`starting_mission` starts it from the path each agent flies
(:func:`heading_start`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from models.arguments import check_integer, check_real, harvesting_mission, seed_of
from models.mission import HEADING_LEG_RULE, MissionError, shortest_heading_leg, validate
from models.motion import build_motion
from models.spec import (MAX_HEADINGS, TPBVP_STEPS, AgentSpec, EllipseSequenceSpec, EllipseSpec, FourierSpec,
                         HeadingsSpec, MissionSpec)
from policies.ipa import simulate_with_gradient
from policies.trajectories import agent_theta, theta_of, with_theta

FAMILIES = ("ellipse", "fourier", "ellipses", "headings")
AIMS = ("centroid", "farthest")
DEFAULT_AIM = {"ellipse": "centroid", "fourier": "centroid", "ellipses": "farthest"}
"""Where a built start curve reaches (:func:`start_curve`): the centroid of its targets, or
the one farthest from the base. By measurement (``python benchmarks/start_curves.py``): a
sequence's ellipses, each serving a narrow angular group, do better sent out to a target, so
that each passes one and excites events (Section 3.3); single curves over a wide group do
better aimed at the centroid. A ``headings`` start follows the agent's own path (no aim)."""
MAX_ELLIPSES = 6
"""The search over E_j (:func:`search_ellipses`) stops at this many ellipses per agent."""
MAX_STEP = 10.0
"""``step`` (nu_0) is at most this: a first move of ten times the space's size leaves the space
from anywhere, and far larger ones overflow the curves' coefficients."""
TERMS = ("J", "J1", "J2", "J3", "J4", "Jf")
HISTORY_COLUMNS = ("iteration", "seed", *TERMS, "grad_norm", "nu", "step", "backtracks", "penalty")
"""``penalty``: M_C sum C_j of (4.76), part of J (0 but for ``ellipses`` motions)."""


@dataclass
class OptimizeResult:
    """What :func:`optimize` found.

    ``mission`` / ``theta``: the best evaluated iterate (lowest J); ``best_iteration`` its row
    in ``history`` (one row per evaluated iterate, columns :data:`HISTORY_COLUMNS`; ``step`` is
    the length of the move taken from that iterate, 0 on the last row); ``stopped``: why the
    loop ended (``"iterations"``, ``"tolerance"``, ``"no feasible step"``, ``"zero gradient"``,
    ``"non-finite gradient"``: a numerical failure of the estimator, not a stationary point).
    """

    mission: MissionSpec
    theta: np.ndarray
    history: pd.DataFrame
    best_iteration: int
    stopped: str
    thetas: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Theta of every evaluated iterate, in history order."""

    @property
    def J_start(self) -> float:
        return float(self.history["J"].iloc[0])

    @property
    def J_best(self) -> float:
        return float(self.history["J"].iloc[self.best_iteration])


def is_stochastic(mission: MissionSpec) -> bool:
    """True if some target's inflow is random (then the seed changes the sample path)."""
    return any(t.arrival.kind != "constant" for t in mission.targets)


def ellipse_mask(mission: MissionSpec) -> np.ndarray:
    """Boolean mask over Theta of the ellipse semi-axes a_j, b_j."""
    mask = []
    for agent in mission.agents:
        n = agent_theta(agent).size
        part = np.zeros(n, dtype=bool)
        if isinstance(agent.motion, EllipseSpec):
            part[2:4] = True
        if isinstance(agent.motion, EllipseSequenceSpec):
            part[(np.arange(n) % 5 == 2) | (np.arange(n) % 5 == 3)] = True
        mask.append(part)
    return np.concatenate(mask) if mask else np.zeros(0, dtype=bool)


def space_size(mission: MissionSpec) -> float:
    (x0, x1), (y0, y1) = mission.space
    return max(x1 - x0, y1 - y0)


def optimize(
    mission: MissionSpec,
    *,
    iterations: int = 50,
    step: float = 0.05,
    decay: float = 10.0,
    tol: float = 1e-3,
    window: int = 10,
    seed: int | None = None,
    exact: bool = True,
    sweep: str = "adjoint",
    min_axis: float = 1e-2,
    max_backtracks: int = 30,
    reject: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> OptimizeResult:
    """Minimize J over Theta by (4.38) from the curves ``mission`` flies (see the module
    docstring). ``step`` is nu_0 (first move = ``step`` times the space size), ``decay`` the
    iteration count at which the step has halved, ``seed`` the base seed (default: the
    mission's, else 0), ``reject`` returns to the best iterate with half the step after an
    iterate that did not improve J, and doubles it back after one that did (deterministic
    inflow only). ``exact`` and ``sweep`` choose the IPA estimator's form and direction
    (:func:`policies.ipa.simulate_with_gradient`). ``progress`` is called with each history
    row as it is recorded.
    Raises ValueError if no agent flies a curve or headings, a parameter is out of range, or
    ``reject`` is asked for with random inflow."""
    mission = harvesting_mission(mission, "optimize")
    check_integer("iterations", iterations, 1)
    check_integer("window", window, 1)
    check_integer("max_backtracks", max_backtracks, 0)
    for name, value in (("step", step), ("decay", decay), ("min_axis", min_axis)):
        check_real(name, value, above=0.0)
    check_real("tol", tol, at_least=0.0)
    if step > MAX_STEP:
        raise ValueError(f"step: at most {MAX_STEP:g} (a first move of {MAX_STEP:g} times the "
                         f"space's size), got {step!r}")
    theta = theta_of(mission)
    if theta.size == 0:
        raise ValueError("agents: no agent flies an ellipse, a Fourier curve or headings (nothing to optimize)")
    base_seed = seed_of(seed, mission)
    stochastic = is_stochastic(mission)
    if reject and stochastic:
        raise ValueError("reject: applies to deterministic inflow only (one sample path's J is "
                         "noise with random inflow)")
    L = space_size(mission)
    axes = ellipse_mask(mission)
    current = validate(mission)
    rows: list[dict] = []
    thetas: list[np.ndarray] = []
    best = (math.inf, -1, current, theta, None)
    stopped = "iterations"
    scale = 1.0
    for l in range(iterations):
        run_seed = base_seed + l if stochastic else base_seed
        result, estimator = simulate_with_gradient(current, seed=run_seed, exact=exact, sweep=sweep)
        grad = estimator.gradient()
        s = result.summary
        norm = float(np.linalg.norm(grad))
        row = {"iteration": l, "seed": run_seed, **{k: float(s[k]) for k in TERMS},
               "grad_norm": norm, "nu": 0.0, "step": 0.0, "backtracks": 0, "penalty": float(s["penalty"])}
        rows.append(row)
        thetas.append(np.array(theta))
        if s["J"] < best[0]:
            if l > 0 and reject:  # an improving move: the step grows back
                scale = min(1.0, 2.0 * scale)
            best = (float(s["J"]), l, current, theta, grad)
        elif reject:  # back to the best iterate, half the step from there
            _, _, current, theta, grad = best
            norm = float(np.linalg.norm(grad))
            scale *= 0.5
        nu = scale * step / (1.0 + l / decay)
        row["nu"] = nu
        if l + 1 == iterations:
            _report(progress, row)
            break
        if _converged(rows, window, tol):
            stopped = "tolerance"
            _report(progress, row)
            break
        if not math.isfinite(norm) or norm == 0.0:
            stopped = "zero gradient" if norm == 0.0 else "non-finite gradient"
            _report(progress, row)
            break
        proposal = theta - nu * L * grad / norm
        proposal[axes] = np.maximum(proposal[axes], min_axis * L)
        moved = _feasible(current, theta, proposal, max_backtracks)
        if moved is None:
            stopped = "no feasible step"
            row["backtracks"] = max_backtracks + 1
            _report(progress, row)
            break
        new_theta, current, k = moved
        row["step"] = float(np.linalg.norm(new_theta - theta))
        row["backtracks"] = k
        theta = new_theta
        _report(progress, row)
    history = pd.DataFrame(rows, columns=list(HISTORY_COLUMNS))
    _, best_l, best_mission, best_theta, _ = best
    return OptimizeResult(best_mission, np.array(best_theta), history, best_l, stopped, thetas)


def search_ellipses(mission: MissionSpec, *, first: int = 1, max_ellipses: int = MAX_ELLIPSES,
                    aim: str | None = None,
                    **options) -> tuple[list[tuple[tuple[int, ...], OptimizeResult]], int]:
    """The search over E_j of Section 4.3, per agent: optimize (``options`` go to
    :func:`optimize`) from start curves with ``first`` ellipses for every agent
    (:func:`starting_mission`, aimed by ``aim``), then, agent by agent, with one more ellipse
    for that agent (the others at their best counts so far), keeping a count when it lowers the
    best J. It stops when E_j + 1 is no better than E_j for every agent (or E_j is
    ``max_ellipses``). Each count vector is optimized once; a ``progress`` callback of
    ``options`` gets each history row with the trial's counts under ``"ellipses"``. Returns
    every (counts, result) tried, in order, and the index of the best."""
    if not 1 <= first <= max_ellipses:
        raise ValueError(f"ellipses: need 1 <= first <= max_ellipses, got {first}, {max_ellipses}")
    progress = options.pop("progress", None)

    def trial(counts: tuple[int, ...]) -> tuple[tuple[int, ...], OptimizeResult]:
        labelled = None if progress is None else lambda row: progress({**row, "ellipses": counts})
        start = starting_mission(mission, "ellipses", ellipses=counts, aim=aim)
        return counts, optimize(start, progress=labelled, **options)

    tried = [trial((first,) * mission.N)]
    best, improved = 0, True
    while improved:
        improved = False
        for j in range(mission.N):
            counts = tried[best][0]
            if counts[j] >= max_ellipses:
                continue
            more = counts[:j] + (counts[j] + 1,) + counts[j + 1:]
            if any(done == more for done, _ in tried):  # no better when tried; a rerun repeats it
                continue
            tried.append(trial(more))
            if tried[-1][1].J_best < tried[best][1].J_best:
                best, improved = len(tried) - 1, True
    return tried, best


def _report(progress: Callable[[dict], None] | None, row: dict) -> None:
    if progress is not None:
        progress(dict(row))


def _converged(rows: list[dict], window: int, tol: float) -> bool:
    """Relative improvement of the best J over the last ``window`` iterations below ``tol``
    (strictly: with ``tol = 0`` the loop never stops here, even when no iterate improved)."""
    if len(rows) <= window:
        return False
    J = np.minimum.accumulate([r["J"] for r in rows])
    before, now = J[-1 - window], J[-1]
    return (before - now) < tol * max(abs(before), 1e-12)


def _feasible(mission: MissionSpec, theta: np.ndarray, proposal: np.ndarray,
              max_backtracks: int) -> tuple[np.ndarray, MissionSpec, int] | None:
    """The first of theta + 2^-k (proposal - theta), k = 0..max_backtracks, whose mission
    :func:`models.mission.validate` accepts: (theta, validated mission, k), or None."""
    delta = proposal - theta
    for k in range(max_backtracks + 1):
        candidate = theta + delta * 0.5**k
        if not np.isfinite(candidate).all():  # an overflowing move is no curve
            continue
        try:
            return candidate, validate(with_theta(mission, candidate)), k
        except MissionError:
            continue
    return None


# ---------------------------------------------------------------------------------- start curves


def starting_mission(mission: MissionSpec, family: str, harmonics: int = 2,
                     ellipses: int | tuple[int, ...] = 1, aim: str | None = None,
                     steps: int | None = None) -> MissionSpec:
    """The mission with every agent flying a curve of ``family``: agents that already fly one
    keep it (an ellipse sequence only if it has E_j ellipses: ``ellipses``, one count for
    every agent or one per agent; headings only if there are ``steps``, or any number if
    ``steps`` is None); the others get a start curve (:func:`start_curve`) reaching toward
    ``aim`` (default :data:`DEFAULT_AIM` of the family), or for ``headings`` the path they fly
    now (:func:`heading_start`, on ``steps`` steps, default :data:`models.spec.TPBVP_STEPS`).
    ``steps`` applies to ``headings`` only. Raises ValueError for an unknown family or aim, or
    steps whose legs are too short for the mission, and :class:`models.mission.MissionError` if
    no valid start fits."""
    mission = harvesting_mission(mission, "starting_mission")
    if family not in FAMILIES:
        raise ValueError(f"family: must be one of {', '.join(FAMILIES)}, got {family!r}")
    if family == "headings":
        if aim is not None:
            raise ValueError("aim: a headings start follows the agents' own paths, it has no aim")
        if steps is not None:
            check_integer("steps", steps, 1, MAX_HEADINGS)
        agents = tuple(agent if isinstance(agent.motion, HeadingsSpec) and steps in (None, len(agent.motion.headings))
                       else heading_start(mission, j, steps or TPBVP_STEPS) for j, agent in enumerate(mission.agents))
        return validate(dataclasses.replace(mission, agents=agents))
    aim = DEFAULT_AIM[family] if aim is None else aim
    if aim not in AIMS:
        raise ValueError(f"aim: must be one of {', '.join(AIMS)}, got {aim!r}")
    check_integer("harmonics", harmonics, 1)
    per_agent = isinstance(ellipses, (list, tuple, np.ndarray))
    counts = tuple(ellipses) if per_agent else (ellipses,) * mission.N
    if len(counts) != mission.N:
        raise ValueError(f"ellipses: need one count >= 1 (or one per agent, {mission.N}), got {ellipses!r}")
    for count in counts:
        check_integer("ellipses", count, 1)
    cls = {"ellipse": EllipseSpec, "fourier": FourierSpec, "ellipses": EllipseSequenceSpec}[family]
    groups = _target_groups(mission)
    agents = []
    for j, agent in enumerate(mission.agents):
        m = agent.motion
        if isinstance(m, cls) and not (isinstance(m, EllipseSequenceSpec) and len(m.ellipses) != counts[j]):
            agents.append(agent)
        else:
            agents.append(start_curve(mission, j, family, harmonics, groups[j], counts[j], aim))
    return validate(dataclasses.replace(mission, agents=tuple(agents)))


def heading_start(mission: MissionSpec, j: int, steps: int) -> AgentSpec:
    """Agent ``j`` on ``steps`` headings of step T / steps that pursue the path it flies now:
    heading k points from the new path's vertex k at the old path's point at time (k + 1) step
    (at full speed the new path cannot follow a slower or curved one exactly; pursuit keeps it
    within a leg of it). Where the two points meet, the previous heading is kept; where the leg
    would leave the space (pursuing a point on its edge), the nearest heading, by whole
    degrees, whose leg stays in it. Raises ValueError if the legs would be numerically zero (too
    many steps) and :class:`models.mission.MissionError` if no leg fits (too few)."""
    agent = mission.agents[j]
    step = mission.horizon / steps
    leg = agent.speed * step
    shortest = shortest_heading_leg(mission.space)
    if leg < shortest:
        raise ValueError(f"steps: {steps} steps of the horizon {mission.horizon:g} are too many (legs of "
                         f"{leg:.3g} at speed {agent.speed!r}, under {shortest:.3g}: {HEADING_LEG_RULE}); "
                         "use fewer steps")
    path = build_motion(agent, mission).position(step * np.arange(1, steps + 1))
    (x0, x1), (y0, y1) = mission.space
    turns = np.radians(np.concatenate(([0.0], np.repeat(np.arange(1.0, 181.0), 2) * np.tile([1.0, -1.0], 180))))
    here = np.array(agent.start, dtype=float)
    headings, theta = [], 0.0
    for target in path:
        offset = target - here
        if np.hypot(*offset) > 0.0:
            theta = math.atan2(offset[1], offset[0])
        ends = here + leg * np.column_stack((np.cos(theta + turns), np.sin(theta + turns)))
        inside = (ends[:, 0] >= x0) & (ends[:, 0] <= x1) & (ends[:, 1] >= y0) & (ends[:, 1] <= y1)
        if not inside.any():
            raise MissionError(f"agents[{j}].motion", f"no headings start fits in the space: a leg of "
                                                      f"{leg:.6g} (speed * T / steps) leaves it in every direction "
                                                      f"from {here.tolist()}; use more steps")
        k = int(np.argmax(inside))
        theta = theta + float(turns[k])
        headings.append(theta)
        here = ends[k]
    return dataclasses.replace(agent, motion=HeadingsSpec(step, tuple(headings)))


def _anchor(mission: MissionSpec, agent: AgentSpec) -> np.ndarray:
    """Where a start curve passes at rho = 0: the base if there is one, else the agent's start."""
    if mission.base is not None:
        return np.array(mission.base.position, dtype=float)
    return np.array(agent.start, dtype=float)


def _target_groups(mission: MissionSpec) -> list[list[int]]:
    """Targets split among the agents by angle around the base (or the space's centre):
    contiguous groups of the targets sorted by angle, as even in size as possible."""
    return _split_by_angle(mission, list(range(mission.M)), mission.N)


def _split_by_angle(mission: MissionSpec, targets: list[int], parts: int) -> list[list[int]]:
    """``targets`` sorted by angle around the base (or the space's centre) and cut into
    ``parts`` contiguous groups as even in size as possible."""
    if mission.base is not None:
        center = np.array(mission.base.position)
    else:
        center = np.array([sum(mission.space[0]) / 2, sum(mission.space[1]) / 2])
    angles = {i: math.atan2(mission.targets[i].position[1] - center[1],
                            mission.targets[i].position[0] - center[0]) for i in targets}
    order = sorted(targets, key=lambda i: (angles[i], i))
    bounds = np.linspace(0, len(order), parts + 1).round().astype(int) if parts else []
    return [order[bounds[k]:bounds[k + 1]] for k in range(parts)]


def start_curve(mission: MissionSpec, j: int, family: str, harmonics: int,
                targets: list[int], ellipses: int = 1, aim: str = "centroid") -> AgentSpec:
    """A start curve for agent ``j`` through its anchor (:func:`_anchor`), reaching toward the
    ``aim`` point of ``targets`` (their centroid, or the one farthest from the anchor): an
    ellipse with semi-major axis a = half the distance to that point (clamped to
    [0.05 L, 0.4 L]), b = a / 2, its far vertex at the point; or the
    same loop as a first Fourier harmonic (frequency [1, 1]) plus ``harmonics - 1`` harmonics of
    amplitude 0.01 L; or, for ``ellipses``, one such ellipse toward each of ``ellipses`` groups
    of ``targets`` split by angle (:func:`_split_by_angle`), all through the anchor. The curve
    is shrunk by 0.8 until it lies inside the space."""
    agent = mission.agents[j]
    L = space_size(mission)
    anchor = _anchor(mission, agent)
    fallback = 2 * math.pi * j / max(mission.N, 1)
    if family == "ellipses":
        loops = [_loop(mission, anchor, group, fallback + 2 * math.pi * k / ellipses, aim)
                 for k, group in enumerate(_split_by_angle(mission, targets, ellipses))]
    else:
        loops = [_loop(mission, anchor, targets, fallback, aim)]
    for _ in range(60):
        if family == "ellipses":
            motion = EllipseSequenceSpec(tuple(_curve("ellipse", anchor, u, a, 0.5 * a, 1, 0.0)
                                               for u, a in loops))
        else:
            (u, a), = loops
            motion = _curve(family, anchor, u, a, 0.5 * a, harmonics, 0.01 * L)
        # every curve passes the anchor at rho = 0; its computed point there can round to just
        # outside a space whose corner the anchor is
        candidate = dataclasses.replace(agent, motion=motion, start=tuple(float(x) for x in anchor))
        agents = list(mission.agents)
        agents[j] = candidate
        try:
            validate(dataclasses.replace(mission, agents=tuple(agents)))
            return candidate
        except MissionError as exc:
            if not exc.args or "motion" not in str(exc):
                raise
        loops = [(u, a * 0.8) for u, a in loops]
    raise MissionError(f"agents[{j}].motion", "no start curve through the base fits in the space")


def _loop(mission: MissionSpec, anchor: np.ndarray, targets: list[int],
          fallback: float, aim: str) -> tuple[np.ndarray, float]:
    """Direction u from the anchor toward the ``aim`` point of ``targets`` (the centroid or
    the target farthest from the anchor; the angle ``fallback`` if there are none) and the
    semi-major axis a = half that distance, clamped to [0.05 L, 0.4 L]."""
    L = space_size(mission)
    points = np.array([mission.targets[i].position for i in targets], float).reshape(-1, 2)
    if not targets:
        point = anchor
    elif aim == "centroid":
        point = points.mean(axis=0)
    else:
        point = points[np.argmax(np.linalg.norm(points - anchor, axis=1))]
    offset = point - anchor
    dist = float(np.linalg.norm(offset))
    u = offset / dist if dist > 1e-9 * L else np.array([math.cos(fallback), math.sin(fallback)])
    return u, min(max(0.5 * dist, 0.05 * L), 0.4 * L)


def _curve(family: str, anchor: np.ndarray, u: np.ndarray, a: float, b: float,
           harmonics: int, small: float) -> EllipseSpec | FourierSpec:
    """An ellipse centred at anchor + a u with its a axis along u, starting (rho = 0) at the
    anchor; or that ellipse written as the first harmonic of (4.77)."""
    center = anchor + a * u
    if family == "ellipse":
        phi = math.atan2(-u[1], -u[0])  # rho = 0 point: center + a (cos phi, sin phi) = anchor
        return EllipseSpec((float(center[0]), float(center[1])), (a, b), phi)
    # s(theta) = center - a u cos(theta) + b v sin(theta), theta = 2 pi rho; v = u rotated +90
    v = np.array([-u[1], u[0]])
    amp, phase = [], []
    for k in range(2):
        s_coef, c_coef = b * v[k], -a * u[k]  # R sin(theta + p) = R cos p sin + R sin p cos
        amp.append(math.hypot(s_coef, c_coef))
        phase.append(math.atan2(c_coef, s_coef))
    extra = harmonics - 1
    return FourierSpec((1.0, 1.0), (amp[0], *[small] * extra), (amp[1], *[small] * extra),
                       (phase[0], *[0.0] * extra), (phase[1], *[0.0] * extra))
