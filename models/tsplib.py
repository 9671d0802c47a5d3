"""TSPLIB instances (Reinelt 1991): reading ``.tsp`` / ``.opt.tour`` files, the TSPLIB distance
functions, and the MRCP mission of thesis Section 2.6 built from an instance.

Distances follow TSPLIB95: EUC_2D is nint(sqrt(dx^2 + dy^2)) with nint(x) = (int)(x + 0.5);
ATT (pseudo-Euclidean) is r = sqrt((dx^2 + dy^2) / 10), t = nint(r), d = t + 1 if t < r else t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec

METRICS = ("EUC_2D", "ATT")
BUNDLED = Path(__file__).resolve().parent / "data" / "tsplib"
"""The eleven instances of thesis Table 2.1 shipped with edmas, TSPLIB's files unchanged."""


class TsplibError(ValueError):
    """A TSPLIB file that cannot be read; str is ``<file>: <problem>``."""


@dataclass(frozen=True)
class TspInstance:
    """A symmetric TSP with node coordinates: ``coords`` (n, 2), node i is TSPLIB node i + 1."""

    name: str
    coords: np.ndarray
    edge_weight_type: str

    @property
    def dimension(self) -> int:
        return len(self.coords)


def _header_and_body(path: Path, section: str) -> tuple[dict[str, str], list[str]]:
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except OSError as exc:
        raise TsplibError(f"{path}: cannot read: {exc.strerror or exc}") from None
    header: dict[str, str] = {}
    for k, line in enumerate(lines):
        text = line.strip()
        if text == section:
            body = []
            for row in lines[k + 1:]:
                row = row.strip()
                if row in ("EOF", "-1"):
                    break
                if row:
                    body.append(row)
            return header, body
        if ":" in text:
            key, value = text.split(":", 1)
            header[key.strip()] = value.strip()
    raise TsplibError(f"{path}: no {section}")


def read_tsp(path: str | Path) -> TspInstance:
    """Read a TSPLIB ``.tsp`` file with a NODE_COORD_SECTION (EUC_2D or ATT)."""
    path = Path(path)
    header, body = _header_and_body(path, "NODE_COORD_SECTION")
    kind = header.get("EDGE_WEIGHT_TYPE", "")
    if kind not in METRICS:
        raise TsplibError(f"{path}: EDGE_WEIGHT_TYPE {kind!r} not supported ({', '.join(METRICS)})")
    rows = np.array([[float(v) for v in row.split()[:3]] for row in body])
    ids = rows[:, 0].astype(int)
    if not np.array_equal(ids, np.arange(1, len(rows) + 1)):
        raise TsplibError(f"{path}: nodes are not numbered 1..{len(rows)} in order")
    if "DIMENSION" in header and int(header["DIMENSION"]) != len(rows):
        raise TsplibError(f"{path}: DIMENSION {header['DIMENSION']} but {len(rows)} nodes")
    return TspInstance(header.get("NAME", path.stem), rows[:, 1:3].copy(), kind)


def read_tour(path: str | Path) -> np.ndarray:
    """Read a TSPLIB ``.tour`` file: the 0-based node order of its TOUR_SECTION."""
    path = Path(path)
    _, body = _header_and_body(path, "TOUR_SECTION")
    nodes = [int(v) for row in body for v in row.split()]
    if -1 in nodes:
        nodes = nodes[: nodes.index(-1)]
    return np.array(nodes) - 1


def _nint(x: np.ndarray) -> np.ndarray:
    return np.floor(x + 0.5)


def distance_matrix(instance: TspInstance, metric: str | None = None) -> np.ndarray:
    """The n x n TSPLIB distances under ``metric`` (default: the instance's own)."""
    metric = metric or instance.edge_weight_type
    diff = instance.coords[:, None, :] - instance.coords[None, :, :]
    sq = (diff ** 2).sum(-1)
    if metric == "EUC_2D":
        return _nint(np.sqrt(sq))
    if metric == "ATT":
        r = np.sqrt(sq / 10.0)
        t = _nint(r)
        return np.where(t < r, t + 1.0, t)
    raise ValueError(f"metric: must be one of {METRICS}, got {metric!r}")


def tour_length(D: np.ndarray, tour: np.ndarray) -> float:
    """Length of the closed tour (the last node joins back to the first) under D."""
    tour = np.asarray(tour)
    return float(D[tour, np.roll(tour, -1)].sum())


def collection_times(E: np.ndarray, tour: np.ndarray) -> np.ndarray:
    """The times at which an agent of speed 1 leaving ``tour[0]`` reaches each later node of
    ``tour`` along straight legs, under the distances E: the tau_i of (2.4) for that visit order."""
    tour = np.asarray(tour)
    return np.cumsum(E[tour[:-1], tour[1:]])


def is_closed_tour(tour: np.ndarray, n: int) -> bool:
    """True when ``tour`` visits each of the nodes 0..n-1 exactly once."""
    tour = np.asarray(tour)
    return len(tour) == n and np.array_equal(np.sort(tour), np.arange(n))


def tsp_mission(instance: TspInstance, sensing: float | None = None) -> MrcpMissionSpec:
    """Section 2.6: one agent (V = 1) starting at node 0, which is also the base it returns to;
    every other node a target of equal reward 1, linear discount (alpha = 1) with a deadline
    n * diameter that exceeds any tour, and capture radius 0 (the model's minimum). Targets are
    nodes 1..n-1 in order; ``sensing`` limits the agent's range (Section 2.7)."""
    c = instance.coords
    lo, hi = c.min(0), c.max(0)
    hi = np.where(hi > lo, hi, lo + 1.0)
    deadline = instance.dimension * float(math.hypot(*(hi - lo)))
    start = (float(c[0, 0]), float(c[0, 1]))
    targets = tuple(RewardTargetSpec((float(x), float(y)), 1.0, deadline) for x, y in c[1:])
    return MrcpMissionSpec(space=((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))),
                           base=start, targets=targets,
                           agents=(RewardAgentSpec(start, 1.0, sensing),), name=instance.name)
