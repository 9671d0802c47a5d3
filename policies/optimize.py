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

Iterates move along the gradient whether or not J improved (J of one sample path is noisy with
stochastic arrivals); the result is the *best evaluated iterate* (lowest J on its own sample
path). Stopping rule: ``iterations`` evaluations, or the best J improved by less than ``tol``
(relative) over the last ``window`` iterations. With stochastic arrivals (Poisson or random
piecewise-linear inflow) iteration ``l`` uses seed ``base_seed + l`` (a fresh sample path,
common random numbers for nothing); with deterministic inflow every iteration uses
``base_seed``.

Not done yet: the ellipse-through-base penalty M_C C_j (4.72)-(4.73), sequences of E_j
ellipses per agent and the search over E_j, see ``docs/optimize.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from models.mission import MissionError, validate
from models.motion import curve_shape
from models.spec import AgentSpec, EllipseSpec, FourierSpec, MissionSpec
from policies.ipa import simulate_with_gradient
from policies.trajectories import agent_theta, theta_of, with_theta

FAMILIES = ("ellipse", "fourier")
TERMS = ("J", "J1", "J2", "J3", "J4", "Jf")
HISTORY_COLUMNS = ("iteration", "seed", *TERMS, "grad_norm", "nu", "step", "backtracks")


@dataclass
class OptimizeResult:
    """What :func:`optimize` found.

    ``mission`` / ``theta``: the best evaluated iterate (lowest J); ``best_iteration`` its row
    in ``history`` (one row per evaluated iterate, columns :data:`HISTORY_COLUMNS`; ``step`` is
    the length of the move taken from that iterate, 0 on the last row); ``stopped``: why the
    loop ended (``"iterations"``, ``"tolerance"``, ``"no feasible step"``, ``"zero gradient"``).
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
    min_axis: float = 1e-2,
    max_backtracks: int = 30,
    progress: Callable[[dict], None] | None = None,
) -> OptimizeResult:
    """Minimize J over Theta by (4.38) from the curves ``mission`` flies (see the module
    docstring). ``step`` is nu_0 (first move = ``step`` times the space size), ``decay`` the
    iteration count at which the step has halved, ``seed`` the base seed (default: the
    mission's, else 0). ``progress`` is called with each history row as it is recorded.
    Raises ValueError if no agent flies a curve or a parameter is out of range."""
    if iterations < 1:
        raise ValueError(f"iterations: must be >= 1, got {iterations}")
    if not (step > 0 and decay > 0 and tol >= 0 and window >= 1 and min_axis > 0):
        raise ValueError("step, decay, min_axis must be > 0, tol >= 0, window >= 1")
    theta = theta_of(mission)
    if theta.size == 0:
        raise ValueError("agents: no agent flies an ellipse or a Fourier curve (nothing to optimize)")
    base_seed = (mission.seed if mission.seed is not None else 0) if seed is None else int(seed)
    stochastic = is_stochastic(mission)
    L = space_size(mission)
    axes = ellipse_mask(mission)
    current = validate(mission)
    rows: list[dict] = []
    thetas: list[np.ndarray] = []
    best = (math.inf, -1, current, theta)
    stopped = "iterations"
    for l in range(iterations):
        run_seed = base_seed + l if stochastic else base_seed
        result, estimator = simulate_with_gradient(current, seed=run_seed, exact=exact)
        grad = estimator.gradient()
        s = result.summary
        norm = float(np.linalg.norm(grad))
        nu = step / (1.0 + l / decay)
        row = {"iteration": l, "seed": run_seed, **{k: float(s[k]) for k in TERMS},
               "grad_norm": norm, "nu": nu, "step": 0.0, "backtracks": 0}
        rows.append(row)
        thetas.append(np.array(theta))
        if s["J"] < best[0]:
            best = (float(s["J"]), l, current, theta)
        if l + 1 == iterations:
            _report(progress, row)
            break
        if _converged(rows, window, tol):
            stopped = "tolerance"
            _report(progress, row)
            break
        if not (norm > 0.0 and math.isfinite(norm)):
            stopped = "zero gradient"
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
    _, best_l, best_mission, best_theta = best
    return OptimizeResult(best_mission, np.array(best_theta), history, best_l, stopped, thetas)


def _report(progress: Callable[[dict], None] | None, row: dict) -> None:
    if progress is not None:
        progress(dict(row))


def _converged(rows: list[dict], window: int, tol: float) -> bool:
    """Relative improvement of the best J over the last ``window`` iterations below ``tol``."""
    if len(rows) <= window:
        return False
    J = np.minimum.accumulate([r["J"] for r in rows])
    before, now = J[-1 - window], J[-1]
    return (before - now) <= tol * max(abs(before), 1e-12)


def _feasible(mission: MissionSpec, theta: np.ndarray, proposal: np.ndarray,
              max_backtracks: int) -> tuple[np.ndarray, MissionSpec, int] | None:
    """The first of theta + 2^-k (proposal - theta), k = 0..max_backtracks, whose mission
    :func:`models.mission.validate` accepts: (theta, validated mission, k), or None."""
    delta = proposal - theta
    for k in range(max_backtracks + 1):
        candidate = theta + delta * 0.5**k
        try:
            return candidate, validate(with_theta(mission, candidate)), k
        except MissionError:
            continue
    return None


# ---------------------------------------------------------------------------------- start curves


def starting_mission(mission: MissionSpec, family: str, harmonics: int = 2) -> MissionSpec:
    """The mission with every agent flying a curve of ``family``: agents that already fly one
    keep it; the others get a start curve (:func:`start_curve`). Raises ValueError for an unknown
    family and :class:`models.mission.MissionError` if no valid start curve fits."""
    if family not in FAMILIES:
        raise ValueError(f"family: must be one of {', '.join(FAMILIES)}, got {family!r}")
    if harmonics < 1:
        raise ValueError(f"harmonics: must be >= 1, got {harmonics}")
    cls = EllipseSpec if family == "ellipse" else FourierSpec
    groups = _target_groups(mission)
    agents = []
    for j, agent in enumerate(mission.agents):
        if isinstance(agent.motion, cls):
            agents.append(agent)
        else:
            agents.append(start_curve(mission, j, family, harmonics, groups[j]))
    return validate(dataclasses.replace(mission, agents=tuple(agents)))


def _anchor(mission: MissionSpec, agent: AgentSpec) -> np.ndarray:
    """Where a start curve passes at rho = 0: the base if there is one, else the agent's start."""
    if mission.base is not None:
        return np.array(mission.base.position, dtype=float)
    return np.array(agent.start, dtype=float)


def _target_groups(mission: MissionSpec) -> list[list[int]]:
    """Targets split among the agents by angle around the base (or the space's centre):
    contiguous groups of the targets sorted by angle, as even in size as possible."""
    N, M = mission.N, mission.M
    if mission.base is not None:
        center = np.array(mission.base.position)
    else:
        center = np.array([sum(mission.space[0]) / 2, sum(mission.space[1]) / 2])
    angles = [math.atan2(t.position[1] - center[1], t.position[0] - center[0]) for t in mission.targets]
    order = sorted(range(M), key=lambda i: (angles[i], i))
    bounds = np.linspace(0, M, N + 1).round().astype(int) if N else []
    return [order[bounds[j]:bounds[j + 1]] for j in range(N)]


def start_curve(mission: MissionSpec, j: int, family: str, harmonics: int,
                targets: list[int]) -> AgentSpec:
    """A start curve for agent ``j`` through its anchor (:func:`_anchor`), reaching toward the
    centroid of ``targets``: an ellipse with semi-major axis a = half the distance to the
    centroid (clamped to [0.05 L, 0.4 L]), b = a / 2, its far vertex at the centroid; or the
    same loop as a first Fourier harmonic (frequency [1, 1]) plus ``harmonics - 1`` harmonics of
    amplitude 0.01 L. The curve is shrunk by 0.8 until it lies inside the space."""
    agent = mission.agents[j]
    L = space_size(mission)
    anchor = _anchor(mission, agent)
    if targets:
        centroid = np.mean([mission.targets[i].position for i in targets], axis=0)
    else:
        centroid = anchor
    offset = centroid - anchor
    dist = float(np.linalg.norm(offset))
    if dist > 1e-9 * L:
        u = offset / dist
    else:
        angle = 2 * math.pi * j / max(mission.N, 1)
        u = np.array([math.cos(angle), math.sin(angle)])
    a = min(max(0.5 * dist, 0.05 * L), 0.4 * L)
    for _ in range(60):
        motion = _curve(family, anchor, u, a, 0.5 * a, harmonics, 0.01 * L)
        start = tuple(float(x) for x in curve_shape(motion, tuple(anchor)).point(0.0))
        candidate = dataclasses.replace(agent, motion=motion, start=start)
        agents = list(mission.agents)
        agents[j] = candidate
        try:
            validate(dataclasses.replace(mission, agents=tuple(agents)))
            return candidate
        except MissionError as exc:
            if not exc.args or "motion" not in str(exc):
                raise
        a *= 0.8
    raise MissionError(f"agents[{j}].motion", "no start curve through the base fits in the space")


def _curve(family: str, anchor: np.ndarray, u: np.ndarray, a: float, b: float,
           harmonics: int, small: float) -> EllipseSpec | FourierSpec:
    """An ellipse centred at anchor + a u with its a axis along u, starting (rho = 0) at the
    anchor; or that ellipse written as the first harmonic of (4.74)."""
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
