"""The objective of a run: J1, J2, J3, J4, Jf and J of P4.2 (4.11)-(4.22), normalized as in
Section 4.1.7, and its Chapter 3 form for data collection (P3.2, (3.25), (3.48)).

Both engines use the integrand below, so they score a path identically; they differ only in
how they integrate it (Gauss-Legendre per mode against a Riemann sum).

Normalizing factors (Section 4.1.7), with our two generalizations documented in
``docs/model.md``: sigma_i(0) is read as the mean inflow rate, and the data upper bound
T * sum sigma_i also counts the initial contents sum X_i(0) (identical in the thesis cases,
which start empty; it keeps the factors positive for missions without inflow).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from des import quadrature
from models.hull import InverseDistanceMoments, mission_moments
from models.motion import Motion, base_penalty
from models.spec import MissionSpec


@dataclass(frozen=True)
class Normalizers:
    """M_X = M_Y = M_Z, M_I, M_R of Section 4.1.7."""

    M_X: float
    M_I: float
    M_R: float


def normalizers(spec: MissionSpec) -> Normalizers:
    (x0, x1), (y0, y1) = spec.space
    L1, L2 = x1 - x0, y1 - y0
    T = spec.horizon
    data = T * sum(t.arrival.mean_rate for t in spec.targets) + sum(t.initial for t in spec.targets)
    data = data if data > 0.0 else 1.0
    factors = spec.M + (1 if spec.delivers else 0)  # distances in the idling product (4.15)
    M_I = float(np.logaddexp(0.0, factors * np.log(np.hypot(L1, L2))))
    r_bar = float(np.mean([min(t.range_for(j) for j in range(spec.N)) for t in spec.targets]))
    M_R = L1 * L2 * (L1**2 + L2**2) / r_bar * data
    return Normalizers(M_X=data, M_I=M_I, M_R=M_R)


def weights(spec: MissionSpec) -> tuple[np.ndarray, float]:
    """The coefficients of (J1, J2, J3, J4) and of Jf in J: the one place both the score and
    the IPA gradient (:mod:`policies.ipa`) take them from.

    Harvesting, P4.2 (4.22): J = q J1 - (1 - q) J2 + J3 + J4 + Jf. Collection: P3.2 ((3.58), over
    Theta (3.59)), J = J1 + J4 (the potential term (3.48), normalized as J4); P3.1 ((3.25), over
    Theta (3.42)), J = J1.
    """
    if spec.delivers:
        return np.array([spec.q, -(1.0 - spec.q), 1.0, 1.0]), 1.0
    return np.array([1.0, 0.0, 0.0, 1.0 if spec.objective == "P3.2" else 0.0]), 0.0


class Objective:
    """Integrands of J1..J4 at given states and agent positions, and the final score."""

    def __init__(self, spec: MissionSpec) -> None:
        self.spec = spec
        self.norm = normalizers(spec)
        self.weights, self.final_weight = weights(spec)
        self.alpha = np.array([t.weight for t in spec.targets])
        self.w = np.array([t.position for t in spec.targets], dtype=float)
        self.r = np.array([[t.range_for(j) for j in range(spec.N)] for t in spec.targets], dtype=float)
        base = spec.base if spec.delivers else None
        self.wB = None if base is None else np.asarray(base.position, float)
        self.rB = None if base is None else np.array([base.range_for(j) for j in range(spec.N)], float)
        r_i = self.r.min(axis=1)  # r_i = min_j r_ij in (4.17)
        r_B = None if base is None else float(self.rB.min())
        self.moments, self.base_moments, self.hull = mission_moments(self.w, r_i, self.wB, r_B)
        if base is not None:  # the disks of the idling product (4.15): the targets, then the base
            self.disk_centers = np.vstack((self.w, self.wB[None, :]))  # (M + 1, 2)
            self.disk_radii = np.vstack((self.r, self.rB[None, :]))  # (M + 1, N)
        # stacked moments: sum_i alpha_i X_i (|s|^2 m0_i - 2 s.m1_i + m2_i) in one einsum
        self._m0 = np.array([m.m0 for m in self.moments])
        self._m1 = np.array([m.m1 for m in self.moments])
        self._m2 = np.array([m.m2 for m in self.moments])

    def integrand(self, X: np.ndarray, Z: np.ndarray, Y: np.ndarray, S: np.ndarray,
                  disks: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """(J1, J2, J3, J4)(t) at n instants: X (M, n), Z (M, N, n), Y (M, n), S (N, n, 2), and
        the idling product's distances at S if known (:meth:`disk_distances`).

        J1 (4.11), J2 (4.12), J3 (4.16) with I_j of (4.15) in log-sum form so it cannot
        overflow, J4 (4.20) from the hull moments (a quadratic in s_j per target).
        Returns shape (4, n).
        """
        nz = self.norm
        a = self.alpha
        j1 = a @ X / nz.M_X
        j2 = a @ Y / nz.M_X if self.spec.delivers else np.zeros(X.shape[1])
        j3 = self.idling(S, disks) if self.spec.delivers else np.zeros(X.shape[1])
        aX = a[:, None] * X  # (M, n)
        s2 = np.einsum("jnk,jnk->jn", S, S)
        j4 = np.einsum("in,i,jn->n", aX, self._m0, s2) - 2.0 * np.einsum("in,ik,jnk->n", aX, self._m1, S)
        j4 = j4 + S.shape[0] * (self._m2 @ aX)
        if self.base_moments is not None:
            j4 = j4 + np.einsum("i,ijn,jn->n", a, Z, self.base_moments.quadratic(S))
        return np.stack((j1, j2, j3, j4 / nz.M_R))

    def disk_distances(self, S: np.ndarray, agents: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The distances of the idling product (4.15) at n instants from the positions S
        (N, n, 2): d (M + 1, N, n) from each target, then from the base, and sum log d^+ over
        them (N, n; -inf where the agent is within some range). Missions with a base only.
        ``agents``: S holds only these agents' positions (their ranges set d^+)."""
        c = self.disk_centers
        radii = self.disk_radii if agents is None else self.disk_radii[:, agents]
        d = np.hypot(S[None, :, :, 0] - c[:, None, None, 0], S[None, :, :, 1] - c[:, None, None, 1])
        with np.errstate(divide="ignore"):
            log_prod = np.log(np.maximum(d - radii[:, :, None], 0.0)).sum(axis=0)
        return d, log_prod

    def idling(self, S: np.ndarray, disks: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """J3(t) (4.15)-(4.16) at n instants from the positions S (N, n, 2) (or their
        :meth:`disk_distances`), in log-sum form log(1 + prod d^+) = logaddexp(0, sum log d^+)
        so that it cannot overflow."""
        _, log_prod = self.disk_distances(S) if disks is None else disks
        return np.logaddexp(0.0, log_prod).sum(axis=0) / self.norm.M_I

    def idling_refinement(self, motions: list[Motion], a: float, b: float, max_panel: float, weights: np.ndarray,
                          disks: tuple[np.ndarray, np.ndarray], j3: np.ndarray) -> float:
        """What int_a^b J3 dt of (4.16) over one mode, with I_j of (4.15), gains on panels where
        the mode's rule (:func:`des.quadrature.nodes` (a, b, max_panel), its ``weights``) does
        not resolve it, normalized as J3: 0 where it does (the score is then the rule's to the
        last bit).

        Within a mode I_j is analytic but can have features narrower than a panel: where agent
        j's path grazes a range circle, log(1 + Q d^+) (Q the product of the other d^+) has a
        singularity at a time distance of about sqrt(2 r (d^+ + 1 / Q)) / v, and where a curve
        turns sharply the position turns on the turn's time scale. The rule's J3 integrand
        ``j3`` at its nodes (:meth:`integrand`) says whether the rule resolves the integral
        (:func:`des.quadrature.unresolved`); mostly it does, and nothing is evaluated. Where it
        does not, or an idle agent's path has a kink inside the mode, each idle agent's I_j
        (from ``disks``, the rule's :meth:`disk_distances`) is integrated on the panels of
        :func:`des.quadrature.adaptive_nodes`: cut at the path's kinks, bisected where the
        Legendre tail of I_j says the rule errs, errors measured against the integrals over
        the horizon."""
        log_prod = disks[1]
        idle = np.flatnonzero(np.isfinite(log_prod).any(axis=1)).tolist()  # out of every range
        cuts = [motions[j].breakpoints(a, b) for j in idle]
        if not idle or (not any(c.size for c in cuts)
                        and not quadrature.unresolved(j3, a, b, max_panel, span=self.spec.horizon)):
            return 0.0
        gain = 0.0
        for j, kinks in zip(idle, cuts):
            motion, terms = motions[j], np.logaddexp(0.0, log_prod[j])

            def idling(u: np.ndarray, j: int = j, motion: Motion = motion) -> np.ndarray:
                return np.logaddexp(0.0, self.disk_distances(motion.position(u)[None], [j])[1][0])

            _, w, values, source = quadrature.adaptive_nodes(terms, idling, a, b, max_panel, cuts=kinks,
                                                             span=self.spec.horizon)
            if (source < 0).any():
                gain += w @ values - weights @ terms
        return gain / self.norm.M_I

    def score(self, integrals: np.ndarray, Z_final: np.ndarray) -> dict[str, float]:
        """J and its components from the time integrals of (J1..J4) and Z(T).

        Components are reported as time averages (1/T) int J_k dt, with Jf of (4.21) (0 for
        collection), and combined by :func:`weights`. Under P3.1 J4 is still reported, as a
        diagnostic, but has weight 0.
        """
        T = self.spec.horizon
        j1, j2, j3, j4 = (float(v) / T for v in integrals)
        jf = float(self.alpha @ Z_final.sum(axis=1)) / (T * self.norm.M_X) if self.spec.delivers else 0.0
        J = float(self.weights @ np.array([j1, j2, j3, j4])) + self.final_weight * jf
        penalty = base_penalty(self.spec)  # M_C sum C_j of J_e (4.76): in J, not in J1..J4
        return {"J": J + penalty, "J1": j1, "J2": j2, "J3": j3, "J4": j4, "Jf": jf, "penalty": penalty}


__all__ = ["InverseDistanceMoments", "Normalizers", "Objective", "normalizers", "weights"]
