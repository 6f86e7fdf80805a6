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
V, P the costate is λ = Λδx, Λ = S + V(S_f⁻¹ − P)⁻¹Vᵀ, so

    δu = −R⁻¹BᵀΛ δx,

which is Eq. (10) for S_f → ∞ and stays bounded (by R⁻¹BᵀS_f) at tf. This is an optimal
control of a well-posed problem at every t — not a heuristic hold — and the gain is continuous
into the hover that follows the plan. S_f = κ·S_∞ with S_∞ the algebraic Riccati solution at
the plan's final (hover) state; κ = `terminal_weight` sets how hard the end is pinned
(κ = 1 reproduces the plain LQR below, κ → ∞ the paper's hard constraint). The default κ = 3
triples the end gain: in the paper's gust simulation (20 seeds) it cuts the final position
error by about a quarter against the plain LQR while the max tension error stays within 2×
Table 3 at tf = 5.0 and 2.8 s; κ = 10 already exceeds that at tf = 5.0 s, κ = 100 saturates.

Law "lqr": the plain time-varying LQR, S(tf) = S_∞, so the gain at tf is the steady hover
gain the runner holds after the plan ends.

How it is computed. Λ is the solution of the same Riccati equation with Λ(tf) = S_f (the
standard identity behind the form above; for "lqr" S_f = S_∞), so both laws are one Riccati
sweep. The Riccati equation is the projection of the linear Hamiltonian system
d/dt [X; Y] = H [X; Y], H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]], Λ = Y X⁻¹. Each step of the grid
propagates it exactly for a constant H, by the matrix exponential of the fourth-order Magnus
exponent Ω = h/2 (H₁ + H₂) + √3/12 h² [H₂, H₁] (H at the two Gauss points), and re-projects:

    Λ_k = (Φ₂₁ + Φ₂₂Λ_{k+1}) (Φ₁₁ + Φ₁₂Λ_{k+1})⁻¹,   Φ = exp(−Ω_k).

The exponential carries the fast, stiff closed-loop modes exactly, so the step is set by how
fast A(t), B(t) change, not by stability: the earlier fixed 2 ms RK4 of (S, V, P) took
2521 steps for a 5 s plan, this takes 159 (≤ 40 ms) and agrees with it to ~1e-4 of the gain
(`benchmarks/controller.py`). The grid
holds every plan node (B(t) has a kink there: u* is linear between nodes), splits each
interval evenly into steps ≤ `max_step_s`, and is graded toward tf, where Λ moves from S_f to
the interior solution within a few milliseconds. The matrix exponentials of all steps are
computed at once (scaling and squaring of a Taylor series, batched), the projection runs
step by step on 12 × 12 matrices. The result is a deterministic function of the plan, the
weights and the law: gains are derived reproducibly from the plan, not stored in it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg.lapack import dgesv
from scipy.sparse import csr_matrix

from groundstation.control.linearize import linearize
from groundstation.control.response import SectorResponse
from groundstation.model import STATE_SIZE, PayloadModel
from groundstation.planning.trajectory import Trajectory

GainLaw = Literal["bryson", "lqr"]
GAIN_LAWS: tuple[str, ...] = ("bryson", "lqr")
DEFAULT_TERMINAL_WEIGHT = 3.0
DEFAULT_MAX_STEP_S = 0.002  # the output grid
DEFAULT_INTEGRATION_STEP_S = 0.04
TERMINAL_FIRST_STEP_S = 0.001
TERMINAL_ZONE_S = 0.1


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
    def vehicles(cls, n_cables: int) -> Weights:
        """For the design on the vehicles as they fly (:mod:`groundstation.control.response`):
        position weighted 3000 times the paper's, tensions 100 times and sector angles 33
        times. Placed vehicles hold the payload by its cables' own pendulum stiffness, which
        Q = I leaves the error to; the tension weight keeps the cables even against it, and
        the sector-angle weight keeps the law off the payload's yaw, which it drove into
        ringing with some tens of milliseconds of delay in the loop, as on PX4 (the sweeps:
        docs/DECISIONS.md, 2026-12-20 and 2026-12-21).
        """
        q = (3000.0,) * 3 + (1.0,) * (STATE_SIZE - 3)
        return cls("vehicles", q, (300.0, 100.0) * n_cables)

    @classmethod
    def named(cls, name: str, n_cables: int) -> Weights:
        makers = {"paper": cls.paper, "bryson-rule": cls.bryson_rule, "vehicles": cls.vehicles}
        if name not in makers:
            raise ValueError(f"weights {name!r}: allowed {sorted(makers)}")
        return makers[name](n_cables)


WEIGHT_SETS: tuple[str, ...] = ("paper", "bryson-rule", "vehicles")


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """Feedback gains along a plan: δu(t) = −gain(t)·δx(t).

    `t_s` (N,) plan time (s); `gain` (N, m, nz); `a_closed` (N, nz, nz) = A − B·gain, the
    closed-loop perturbation dynamics (used to predict δẋ for the setpoint feed-forward);
    nz = 12, or 12 + 2n on the model augmented with the vehicles' `response`.
    Between grid points the gains are meant to be interpolated linearly.
    """

    t_s: np.ndarray
    gain: np.ndarray
    a_closed: np.ndarray
    law: str
    weights: Weights
    terminal_weight: float
    riccati_s: np.ndarray  # (N, nz, nz): Λ(t), the Riccati solution with Λ(tf) = S_f
    response: SectorResponse | None = None


def sweep_grid(t_nodes_s: np.ndarray, max_step_s: float) -> np.ndarray:
    """Times containing every node, each interval split evenly into steps ≤ `max_step_s`."""
    parts = [t_nodes_s[:1]]
    for t0, t1 in itertools.pairwise(t_nodes_s):
        n = max(1, math.ceil((t1 - t0) / max_step_s - 1e-9))
        parts.append(np.linspace(t0, t1, n + 1)[1:])
    return np.concatenate(parts)


def integration_grid(t_nodes_s: np.ndarray, max_step_s: float) -> np.ndarray:
    """:func:`sweep_grid` graded toward tf: also tf − d for d = 1 ms, growing by half each step
    up to `TERMINAL_ZONE_S`, where Λ leaves S_f within milliseconds."""
    grid = sweep_grid(t_nodes_s, max_step_s)
    back, step = [], TERMINAL_FIRST_STEP_S
    while sum(back, 0.0) + step < TERMINAL_ZONE_S:
        back.append(step)
        step *= 1.5
    dist = np.cumsum(back)
    return np.union1d(grid, grid[-1] - dist[dist < grid[-1] - grid[0]])


def hover_riccati(
    a: np.ndarray, b: np.ndarray, weights: Weights, q: np.ndarray | None = None
) -> np.ndarray:
    """S_∞ of the continuous-time algebraic Riccati equation for (A, B, Q, R) (Q: `q`, by
    default the weights' own).

    By the matrix sign function of the Hamiltonian (Newton with determinant scaling; about
    ten 24 × 24 inversions, 0.3 ms against 11 ms for the Schur method of scipy), whose stable
    invariant subspace [I; S] is the null space of sign(H) + I.
    """
    n = a.shape[0]
    q = weights.q if q is None else q
    z = _hamiltonian(a[None], ((b / np.asarray(weights.r_diag)) @ b.T)[None], q)[0]
    for _ in range(_SIGN_MAX_ITER):
        z_inv = np.linalg.inv(z)
        c = abs(np.linalg.det(z)) ** (-1.0 / (2 * n))
        nxt = 0.5 * (c * z + z_inv / c)
        done = np.abs(nxt - z).sum() <= 1e-13 * np.abs(nxt).sum()
        z = nxt
        if done:
            break
    eye = np.eye(n)
    lhs = np.vstack([z[:n, n:], z[n:, n:] + eye])
    rhs = -np.vstack([z[:n, :n] + eye, z[n:, :n]])
    s = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return 0.5 * (s + s.T)


_SIGN_MAX_ITER = 100


def _hamiltonian(a: np.ndarray, brb: np.ndarray, q: np.ndarray) -> np.ndarray:
    """H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]] for stacks of A (…, n, n) and BR⁻¹Bᵀ (…, n, n)."""
    n = q.shape[0]
    ham = np.empty((*a.shape[:-2], 2 * n, 2 * n))
    ham[..., :n, :n] = a
    ham[..., :n, n:] = -brb
    ham[..., n:, :n] = -q
    ham[..., n:, n:] = -np.swapaxes(a, -1, -2)
    return ham


def expm_batch(m: np.ndarray) -> np.ndarray:
    """exp(M) for a stack of square matrices (…, n, n): scaling and squaring of Taylor.

    M is scaled by 2^−s to ‖M‖₁ ≤ 1/2, where the degree-12 Taylor remainder is below
    (1/2)¹³/13! ≈ 2e-14; the polynomial is evaluated by Paterson–Stockmeyer (5 products).
    """
    norm = float(np.abs(m).sum(axis=-2).max()) if m.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x1 = m / 2.0**squarings
    eye = np.eye(m.shape[-1])
    x2 = x1 @ x1
    x3 = x2 @ x1
    x4 = x2 @ x2
    coef = [1.0 / math.factorial(j) for j in range(13)]

    def block(j: int) -> np.ndarray:
        return coef[j] * eye + coef[j + 1] * x1 + coef[j + 2] * x2 + coef[j + 3] * x3

    out = block(0) + x4 @ (block(4) + x4 @ (block(8) + coef[12] * x4))
    for _ in range(squarings):
        out = out @ out
    return out


def sweep(
    model: PayloadModel,
    traj: Trajectory,
    weights: Weights,
    law: GainLaw = "bryson",
    terminal_weight: float = DEFAULT_TERMINAL_WEIGHT,
    max_step_s: float = DEFAULT_MAX_STEP_S,
    integration_step_s: float = DEFAULT_INTEGRATION_STEP_S,
    response: SectorResponse | None = None,
) -> GainSchedule:
    """Gains along `traj` by the law named (see the module docstring), on
    `sweep_grid(traj.t_s, max_step_s)`; the sweep itself steps ≤ `integration_step_s`.
    With the vehicles' sector `response`, on the model of the vehicles as they fly (placed
    around the pose, :func:`linearize`), augmented with the response: the gain then acts on
    [δx, δβ_r, δβ̇_r], the realised-angle states unweighted."""
    if law not in GAIN_LAWS:
        raise ValueError(f"gain law {law!r}: allowed {list(GAIN_LAWS)}")
    if not terminal_weight >= 1.0:
        raise ValueError(f"terminal_weight {terminal_weight}: allowed ≥ 1")
    kappa = float(terminal_weight) if law == "bryson" else 1.0
    t_int = integration_grid(traj.t_s, integration_step_s)
    t_out = sweep_grid(traj.t_s, max_step_s)
    h = np.diff(t_int)
    n_int = len(t_int)
    c = math.sqrt(3.0) / 6.0
    gauss = np.concatenate([t_int[:-1] + (0.5 - c) * h, t_int[:-1] + (0.5 + c) * h])
    t_all = np.concatenate([t_int, gauss, t_out])
    a_all, b_all = linearize(model, traj, t_all, placed=response is not None)
    q = weights.q
    if response is not None:
        a_all, b_all = response.augment(a_all, b_all)
        q = np.zeros((a_all.shape[-1],) * 2)
        q[:STATE_SIZE, :STATE_SIZE] = weights.q
    r_inv = 1.0 / np.asarray(weights.r_diag)
    n_in = 3 * n_int - 2  # grid points, then the Gauss points of every step
    brb = (b_all[:n_in] * r_inv) @ b_all[:n_in].transpose(0, 2, 1)
    s_inf = hover_riccati(a_all[n_int - 1], b_all[n_int - 1], weights, q)
    lam = _riccati_backward(a_all[n_int:n_in], brb[n_int:], q, h, kappa * s_inf)
    a_int, brb_int = a_all[:n_int], brb[:n_int]
    lam_rate = -(a_int.transpose(0, 2, 1) @ lam + lam @ a_int - lam @ brb_int @ lam + q)
    lam_out = _hermite(t_int, lam, lam_rate, t_out)
    a_out, b_out = a_all[n_in:], b_all[n_in:]
    gain = (b_out.transpose(0, 2, 1) * r_inv[None, :, None]) @ lam_out
    return GainSchedule(
        t_s=t_out,
        gain=gain,
        a_closed=a_out - b_out @ gain,
        law=law,
        weights=weights,
        terminal_weight=kappa,
        riccati_s=lam_out,
        response=response,
    )


def _riccati_backward(
    a_gauss: np.ndarray, brb_gauss: np.ndarray, q: np.ndarray, h: np.ndarray, lam_end: np.ndarray
) -> np.ndarray:
    """Λ at every grid point from Λ(tf) = `lam_end`, by Magnus exponentials of H per step.

    `a_gauss`, `brb_gauss` hold A and B R⁻¹Bᵀ at each step's first Gauss points, then at
    each step's second ones; `h` (steps,) are the step lengths.
    """
    steps, n = len(h), q.shape[0]
    ham = _hamiltonian(a_gauss, brb_gauss, q)
    h1, h2 = ham[:steps], ham[steps:]
    hh = h[:, None, None]
    omega = 0.5 * hh * (h1 + h2) + (math.sqrt(3.0) / 12.0) * hh**2 * (h2 @ h1 - h1 @ h2)
    phi = expm_batch(-omega)
    p11, p12 = phi[:, :n, :n], phi[:, :n, n:]
    p21, p22 = phi[:, n:, :n], phi[:, n:, n:]
    lam = np.empty((steps + 1, n, n))
    lam[-1] = lam_end
    for k in range(steps - 1, -1, -1):
        nxt = lam[k + 1]
        # Λ_k = Y X⁻¹ with X, Y = Φ [I; Λ_{k+1}], solved as X_kᵀ Λ_k = Y_kᵀ (Λ symmetric)
        _, _, sol, _ = dgesv((p11[k] + p12[k] @ nxt).T, (p21[k] + p22[k] @ nxt).T)
        lam[k] = 0.5 * (sol + sol.T)
    return lam


def _hermite(t: np.ndarray, y: np.ndarray, dy: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of values `y` with slopes `dy` at `t`, evaluated at `t_out`.

    As two sparse products (two weights per output row) over the flattened matrices.
    """
    k = np.clip(np.searchsorted(t, t_out, side="right") - 1, 0, len(t) - 2)
    h = t[k + 1] - t[k]
    s = (t_out - t[k]) / h
    s2, s3 = s * s, s * s * s
    rows = np.repeat(np.arange(len(t_out)), 2)
    cols = np.stack([k, k + 1], axis=1).ravel()
    shape = (len(t_out), len(t))
    values = csr_matrix(
        (np.stack([2 * s3 - 3 * s2 + 1, 3 * s2 - 2 * s3], 1).ravel(), (rows, cols)), shape
    )
    slopes = csr_matrix(
        (np.stack([(s3 - 2 * s2 + s) * h, (s3 - s2) * h], 1).ravel(), (rows, cols)), shape
    )
    flat = values @ y.reshape(len(t), -1) + slopes @ dy.reshape(len(t), -1)
    return flat.reshape(len(t_out), *y.shape[1:])
