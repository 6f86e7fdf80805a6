"""Closed-loop payload simulation (paper §IV): the one model, RK4, gusts, saturated inputs.

The rotorcraft are assumed to realise the commanded cable forces instantly (the paper's
simulation assumption), so the plant is `PayloadModel.f_ext(x, u, D)` with u the controller's
command, held over each control period and already inside the tension and sector limits, and
D the drag of :mod:`groundstation.sim.disturbance`.
"""

from __future__ import annotations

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
    reference x_ref, u_ref, saturation flags (N, m), wind (N, 3). Row N−1 is the end state
    (its input repeats the last applied one)."""

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    saturated: np.ndarray
    wind_ned_mps: np.ndarray


def simulate(
    model: PayloadModel,
    controller: Controller,
    reference: Trajectory,
    config: SimConfig,
    rng: np.random.Generator,
) -> SimRun:
    """Fly `controller` from the reference's start (plus a random position error) to its end."""
    controller.reset()
    dt = 1.0 / config.rate_hz
    t0, tf = reference.t0_s, reference.tf_s
    n_steps = round((tf - t0) / dt)
    dt = (tf - t0) / n_steps
    wind = config.gust.sequence(n_steps, dt, rng) if config.gust.sigma_mps > 0 else None
    x = reference.state(t0).copy()
    x[0:3] += rng.normal(0.0, config.initial_pos_sigma_m, 3)
    m = model.params.input_size
    ts = t0 + dt * np.arange(n_steps + 1)
    xs = np.empty((n_steps + 1, x.size))
    us, u_refs = np.empty((n_steps + 1, m)), np.empty((n_steps + 1, m))
    x_refs, sats = np.empty_like(xs), np.zeros((n_steps + 1, m), dtype=bool)
    winds = np.zeros((n_steps + 1, 3))
    f_ext, drag = model.f_ext, config.drag
    zero = np.zeros(3)

    def rate(xk: np.ndarray, u: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        force = zero if w is None else drag.force_ned(xk[6:9], w)
        return np.asarray(f_ext(xk, u, force)).ravel()

    cmd = None
    for k in range(n_steps + 1):
        if k % config.steps_per_tick == 0 or k == n_steps:
            cmd = controller.command(float(ts[k]), x)
        xs[k], us[k], u_refs[k], x_refs[k], sats[k] = x, cmd.u, cmd.u_ref, cmd.x_ref, cmd.saturated
        if k == n_steps:
            break
        w = None if wind is None else wind[k]
        if w is not None:
            winds[k] = w
        u = cmd.u
        k1 = rate(x, u, w)
        k2 = rate(x + 0.5 * dt * k1, u, w)
        k3 = rate(x + 0.5 * dt * k2, u, w)
        k4 = rate(x + dt * k3, u, w)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return SimRun(ts, xs, us, x_refs, u_refs, sats, winds)
