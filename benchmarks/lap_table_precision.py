"""How exact a curve's lap tables are (the arc length S(rho) and dS/dTheta of
models.motion.CurveMotion) as an ellipse gets thinner: each against a table of 8 times the
cells at order 14, at 20000 random anomalies (docs/ipa.md, "Precision of the lap tables").

    python benchmarks/lap_table_precision.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from des import quadrature  # noqa: E402
from models.motion import CurveMotion, Ellipse  # noqa: E402

RATIOS = (4, 10, 20, 40, 50, 200)  # major over minor semi-axis


def speed_gradient(shape: Ellipse, rho: np.ndarray) -> np.ndarray:
    """x_rho . d(x_rho)/dTheta / |x_rho|: the integrand of dS/dTheta."""
    t = shape.tangent(rho)
    return np.einsum("...k,...kp->...p", t / np.linalg.norm(t, axis=-1, keepdims=True), shape.tangent_gradient(rho))


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    rho = np.random.default_rng(1).uniform(0.0, 2.0 * np.pi, 20000)
    print(f"{'axis ratio':>10s} {'S error / lap':>14s} {'dS/dTheta error / max':>22s}")
    for ratio in RATIOS:
        shape = Ellipse((5.0, 5.0), (4.0, 4.0 / ratio), 1.0)
        motion = CurveMotion(shape, 1.0)
        fine_edges = np.linspace(0.0, 2.0 * np.pi, 8 * (motion._edges.size - 1) + 1)
        S = quadrature.CellTable(lambda r: np.linalg.norm(shape.tangent(r), axis=-1), fine_edges, 14)(rho)
        dS = quadrature.CellTable(lambda r: speed_gradient(shape, r), fine_edges, 14)(rho)
        s_err = np.max(np.abs(motion._arc_to(rho) - S)) / motion.length
        g_err = np.max(np.abs(motion.arc_gradient_to(rho) - dS)) / np.max(np.abs(dS))
        print(f"{'1/' + str(ratio):>10s} {s_err:14.1e} {g_err:22.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
