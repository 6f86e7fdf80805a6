"""Bryson's backward sweep (paper Eqs. 10–12) and the plain time-varying LQR.

Along a plan x*(t), u*(t) with A(t) = f_x, B(t) = f_u, the perturbation problem (6)

    min ½∫ (δxᵀQδx + δuᵀRδu) dt,  δẋ = Aδx + Bδu,  δx(t0) given,  δx(tf) = 0

is solved by the sweep, integrated backward from tf:

    −Ṡ = AᵀS + SA − SBR⁻¹BᵀS + Q,   S(tf) = 0,   K = R⁻¹BᵀS,
    −V̇ = (A − BK)ᵀV,                V(tf) = I,
     Ṗ = VᵀBR⁻¹BᵀV,                 P(tf) = 0,

and δu = −(K − R⁻¹BᵀVP⁻¹Vᵀ)δx (Eq. 10). P(t) = −W(t) where W is the controllability Gramian
of the remaining horizon, so P⁻¹ blows up as t → tf (like (tf − t)⁻³ for the double
integrators here) and the terminal term saturates the tensions well before tf.

What this module does about it (law "bryson"): the hard terminal constraint δx(tf) = 0 is
replaced by its exact soft counterpart, a terminal cost ½δx(tf)ᵀS_f δx(tf). With the same S,
V, P the costate is λ = (S + V(S_f⁻¹ − P)⁻¹Vᵀ)δx, so

    δu = −(K + R⁻¹BᵀV (S_f⁻¹ − P)⁻¹ Vᵀ) δx,

which is Eq. (10) for S_f → ∞ and stays bounded (by R⁻¹BᵀS_f) at tf. This is an optimal
control of a well-posed problem at every t — not a heuristic hold — and the gain is continuous
into the hover that follows the plan. S_f = κ·S_∞ with S_∞ the algebraic Riccati solution at
the plan's final (hover) state; κ = `terminal_weight` sets how hard the end is pinned
(κ = 1 reproduces the plain LQR below, κ → ∞ the paper's hard constraint). The default κ = 3
triples the end gain: in the paper's gust simulation (20 seeds) it cuts the final position
error by about a quarter against the plain LQR while the max tension error stays within 2×
Table 3 at tf = 5.0 and 2.8 s; κ = 10 already exceeds that at tf = 5.0 s, κ = 100 saturates.

Law "lqr": the plain time-varying LQR, −Ṡ = AᵀS + SA − SBR⁻¹BᵀS + Q with S(tf) = S_∞, so the
gain at tf is the steady hover gain the runner holds after the plan ends.

The sweep is a fixed-step RK4 on a grid that contains every plan node (each interval divided
evenly into steps of at most `max_step_s`), so the result is a deterministic function of the
plan, the weights and the law: gains are derived reproducibly from the plan, not stored in it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import solve_continuous_are

from groundstation.control.linearize import linearize
from groundstation.model import STATE_SIZE, PayloadModel
from groundstation.planning.trajectory import Trajectory

GainLaw = Literal["bryson", "lqr"]
GAIN_LAWS: tuple[str, ...] = ("bryson", "lqr")
DEFAULT_TERMINAL_WEIGHT = 3.0
DEFAULT_MAX_STEP_S = 0.002


@dataclass(frozen=True)
class Weights:
    """Diagonal state and input weights of problem (6): Q (12, state units⁻²), R (2n)."""

    name: str
    q_diag: tuple[float, ...]
    r_diag: tuple[float, ...]

    @property
    def q(self) -> np.ndarray:
        return np.diag(self.q_diag)

    @property
    def r(self) -> np.ndarray:
        return np.diag(self.r_diag)

    @classmethod
    def paper(cls, n_cables: int) -> Weights:
        """§IV.A.3: Q = I₁₂, R = 3·I."""
        return cls("paper", (1.0,) * STATE_SIZE, (3.0,) * (2 * n_cables))

    @classmethod
    def bryson_rule(
        cls,
        n_cables: int,
        pos_m: float = 0.14,
        att_deg: float = 5.0,
        vel_mps: float = 0.15,
        rate_degps: float = 20.0,
        tension_n: float = 0.07,
        beta_deg: float = 0.5,
    ) -> Weights:
        """Appendix B: q_ii = 1/max(δx_i)², r_jj = 1/max(δu_j)² (defaults Eqs. B1–B6)."""
        att, rate, beta = math.radians(att_deg), math.radians(rate_degps), math.radians(beta_deg)
        q = [pos_m**-2] * 3 + [att**-2] * 3 + [vel_mps**-2] * 3 + [rate**-2] * 3
        r = [tension_n**-2, beta**-2] * n_cables
        return cls("bryson-rule", tuple(q), tuple(r))

    @classmethod
    def named(cls, name: str, n_cables: int) -> Weights:
        makers = {"paper": cls.paper, "bryson-rule": cls.bryson_rule}
        if name not in makers:
            raise ValueError(f"weights {name!r}: allowed {sorted(makers)}")
        return makers[name](n_cables)


WEIGHT_SETS: tuple[str, ...] = ("paper", "bryson-rule")


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """Feedback gains along a plan: δu(t) = −gain(t)·δx(t).

    `t_s` (N,) plan time (s); `gain` (N, m, 12); `a_closed` (N, 12, 12) = A − B·gain, the
    closed-loop perturbation dynamics (used to predict δẋ for the setpoint feed-forward).
    """

    t_s: np.ndarray
    gain: np.ndarray
    a_closed: np.ndarray
    law: str
    weights: Weights
    terminal_weight: float
    riccati_s: np.ndarray  # (N, 12, 12): S(t) of the sweep (S(tf) = 0 or S_∞)


def sweep_grid(t_nodes_s: np.ndarray, max_step_s: float) -> np.ndarray:
    """Times containing every node, each interval split evenly into steps ≤ `max_step_s`."""
    parts = [t_nodes_s[:1]]
    for t0, t1 in itertools.pairwise(t_nodes_s):
        n = max(1, math.ceil((t1 - t0) / max_step_s - 1e-9))
        parts.append(np.linspace(t0, t1, n + 1)[1:])
    return np.concatenate(parts)


def hover_riccati(a: np.ndarray, b: np.ndarray, weights: Weights) -> np.ndarray:
    """S_∞ of the continuous-time algebraic Riccati equation for (A, B, Q, R)."""
    return solve_continuous_are(a, b, weights.q, weights.r)


def sweep(
    model: PayloadModel,
    traj: Trajectory,
    weights: Weights,
    law: GainLaw = "bryson",
    terminal_weight: float = DEFAULT_TERMINAL_WEIGHT,
    max_step_s: float = DEFAULT_MAX_STEP_S,
) -> GainSchedule:
    """Gains along `traj` by the law named (see the module docstring)."""
    if law not in GAIN_LAWS:
        raise ValueError(f"gain law {law!r}: allowed {list(GAIN_LAWS)}")
    if not terminal_weight >= 1.0:
        raise ValueError(f"terminal_weight {terminal_weight}: allowed ≥ 1")
    t = sweep_grid(traj.t_s, max_step_s)
    mid = 0.5 * (t[:-1] + t[1:])
    a_all, b_all = linearize(model, traj, np.concatenate([t, mid]))
    a_nodes, b_nodes = a_all[: len(t)], b_all[: len(t)]
    a_mid, b_mid = a_all[len(t) :], b_all[len(t) :]
    q, r_inv = weights.q, np.diag(1.0 / np.asarray(weights.r_diag))
    s_inf = hover_riccati(a_nodes[-1], b_nodes[-1], weights)
    n = STATE_SIZE
    # Backward RK4 on z = (S, V, P) stacked as (3, 12, 12); d/dt along forward time.
    with_vp = law == "bryson"

    def rate(z: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        s = z[0]
        brb = b @ r_inv @ b.T
        out = np.empty_like(z)
        out[0] = -(a.T @ s + s @ a - s @ brb @ s + q)
        if with_vp:
            v = z[1]
            a_k = a - brb @ s
            out[1] = -a_k.T @ v
            out[2] = v.T @ brb @ v
        return out

    z = np.zeros((3 if with_vp else 1, n, n))
    if with_vp:
        z[1] = np.eye(n)
    else:
        z[0] = s_inf
    zs = np.empty((len(t), *z.shape))
    zs[-1] = z
    for k in range(len(t) - 1, 0, -1):
        h = t[k - 1] - t[k]  # negative: backward in time
        k1 = rate(z, a_nodes[k], b_nodes[k])
        k2 = rate(z + 0.5 * h * k1, a_mid[k - 1], b_mid[k - 1])
        k3 = rate(z + 0.5 * h * k2, a_mid[k - 1], b_mid[k - 1])
        k4 = rate(z + h * k3, a_nodes[k - 1], b_nodes[k - 1])
        z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        z[0] = 0.5 * (z[0] + z[0].T)
        zs[k - 1] = z
    s_all = zs[:, 0]
    # λ-coefficient Λ(t): S for "lqr", S + V (S_f⁻¹ − P)⁻¹ Vᵀ for "bryson".
    lam = s_all
    if with_vp:
        v_all, p_all = zs[:, 1], zs[:, 2]
        sf_inv = np.linalg.inv(terminal_weight * s_inf)
        m_all = np.linalg.inv(sf_inv[None] - p_all)
        lam = s_all + v_all @ m_all @ v_all.transpose(0, 2, 1)
    gain = r_inv[None] @ b_nodes.transpose(0, 2, 1) @ lam
    return GainSchedule(
        t_s=t,
        gain=gain,
        a_closed=a_nodes - b_nodes @ gain,
        law=law,
        weights=weights,
        terminal_weight=float(terminal_weight) if with_vp else 1.0,
        riccati_s=s_all,
    )
