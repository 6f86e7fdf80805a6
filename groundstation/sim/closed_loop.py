"""Closed-loop payload simulation (paper §IV): the one model, RK4, gusts, saturated inputs.

The rotorcraft are assumed to realise the commanded cable forces instantly (the paper's
simulation assumption), so the plant is `PayloadModel.f_ext(x, u, D)` with u the controller's
command, held over each control period and already inside the tension and sector limits, and
D the drag of :mod:`groundstation.sim.disturbance`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groundstation.control.command import Controller
from groundstation.model import PayloadModel
from groundstation.planning.trajectory import Trajectory
from groundstation.sim.disturbance import Drag, Gust


@dataclass(frozen=True)
class SimConfig:
    """Integration rate (Hz), control rate (Hz, a divisor of it), disturbances, start error."""

    rate_hz: float = 200.0
    control_hz: float | None = None  # None: a control tick every integration step
    gust: Gust = field(default_factory=Gust)
    drag: Drag = field(default_factory=Drag)
    initial_pos_sigma_m: float = 0.06

    def __post_init__(self) -> None:
        if self.rate_hz < 200:
            raise ValueError(f"integration rate {self.rate_hz} Hz: allowed ≥ 200")
        if self.control_hz is not None:
            ratio = self.rate_hz / self.control_hz
            if self.control_hz <= 0 or abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(
                    f"control rate {self.control_hz} Hz: must divide the integration rate "
                    f"{self.rate_hz} Hz"
                )

    @property
    def steps_per_tick(self) -> int:
        return 1 if self.control_hz is None else round(self.rate_hz / self.control_hz)


@dataclass(frozen=True, eq=False)
class SimRun:
    """One flight: at each step start t_s (N,), state x (N, 12), applied input u (N, m),
    reference x_ref (N, 12), u_ref (N, m), saturation flags (N, m), wind (N, 3). Row N−1 is
    the end state (its input repeats the last applied one). `diverged`: the state stopped
    being finite; it is held at its last finite value from then on.

    A batch of flights (from :func:`simulate_batch`) has the seed axis first in x, u,
    saturated, wind_ned_mps and diverged; t_s and the reference are shared.
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    saturated: np.ndarray
    wind_ned_mps: np.ndarray
    diverged: bool | np.ndarray = False

    def flight(self, i: int) -> SimRun:
        """Flight `i` of a batch."""
        return SimRun(
            self.t_s,
            self.x[i],
            self.u[i],
            self.x_ref,
            self.u_ref,
            self.saturated[i],
            self.wind_ned_mps[i],
            bool(np.asarray(self.diverged)[i]),
        )


def simulate(
    model: PayloadModel,
    controller: Controller,
    reference: Trajectory,
    config: SimConfig,
    rng: np.random.Generator,
) -> SimRun:
    """Fly `controller` from the reference's start (plus a random position error) to its end."""
    return _fly(model, controller, reference, config, [rng], batched=False)


def simulate_batch(
    model: PayloadModel,
    controller: Controller,
    reference: Trajectory,
    config: SimConfig,
    rngs: Sequence[np.random.Generator],
) -> SimRun:
    """The flights of :func:`simulate`, one per generator, integrated together: NumPy and the
    model's mapped right-hand side over the seed axis. Flight i equals
    `simulate(…, rngs[i])` to round-off."""
    if not rngs:
        raise ValueError("simulate_batch needs at least one generator")
    return _fly(model, controller, reference, config, rngs, batched=True)


def _fly(
    model: PayloadModel,
    controller: Controller,
    reference: Trajectory,
    config: SimConfig,
    rngs: Sequence[np.random.Generator],
    batched: bool,
) -> SimRun:
    """RK4 on states of shape (12,) or, batched, (B, 12); each generator draws its wind, then
    its start error, exactly as a single flight does."""
    controller.reset()
    dt = 1.0 / config.rate_hz
    t0, tf = reference.t0_s, reference.tf_s
    n_steps = round((tf - t0) / dt)
    dt = (tf - t0) / n_steps
    gusty = config.gust.sigma_mps > 0
    winds, starts = [], []
    for rng in rngs:
        if gusty:
            winds.append(config.gust.sequence(n_steps, dt, rng))
        x_start = reference.state(t0).copy()
        x_start[0:3] += rng.normal(0.0, config.initial_pos_sigma_m, 3)
        starts.append(x_start)
    x = np.stack(starts) if batched else starts[0]
    wind = (np.stack(winds) if batched else winds[0]) if gusty else None
    lead = x.shape[:-1]
    m = model.params.input_size
    ts = t0 + dt * np.arange(n_steps + 1)
    xs = np.empty((*lead, n_steps + 1, x.shape[-1]))
    us, sats = np.empty((*lead, n_steps + 1, m)), np.zeros((*lead, n_steps + 1, m), dtype=bool)
    x_refs, u_refs = np.empty((n_steps + 1, x.shape[-1])), np.empty((n_steps + 1, m))
    winds_out = np.zeros((*lead, n_steps + 1, 3))
    diverged = np.zeros(lead, dtype=bool)
    drag, zero = config.drag, np.zeros((*lead, 3))
    if batched:
        f_map = model.f_ext.map(len(rngs))

        def rhs(xk: np.ndarray, u: np.ndarray, force: np.ndarray) -> np.ndarray:
            return np.asarray(f_map(xk.T, u.T, force.T)).T
    else:
        f_ext = model.f_ext

        def rhs(xk: np.ndarray, u: np.ndarray, force: np.ndarray) -> np.ndarray:
            return np.asarray(f_ext(xk, u, force)).ravel()

    def rate(xk: np.ndarray, u: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        return rhs(xk, u, zero if w is None else drag.force_ned(xk[..., 6:9], w))

    cmd = None
    for k in range(n_steps + 1):
        if k % config.steps_per_tick == 0 or k == n_steps:
            cmd = controller.command(float(ts[k]), x)
        xs[..., k, :], us[..., k, :], sats[..., k, :] = x, cmd.u, cmd.saturated
        x_refs[k], u_refs[k] = cmd.x_ref, cmd.u_ref
        if k == n_steps:
            break
        w = None if wind is None else wind[..., k, :]
        if w is not None:
            winds_out[..., k, :] = w
        u = cmd.u
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is caught just below
            k1 = rate(x, u, w)
            k2 = rate(x + 0.5 * dt * k1, u, w)
            k3 = rate(x + 0.5 * dt * k2, u, w)
            k4 = rate(x + dt * k3, u, w)
            x_next = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        finite = np.all(np.isfinite(x_next), axis=-1)
        if np.all(finite):
            x = x_next
        else:
            diverged |= ~finite
            x = np.where(finite[..., None], x_next, x)
    return SimRun(
        ts, xs, us, x_refs, u_refs, sats, winds_out, diverged if batched else bool(diverged)
    )
