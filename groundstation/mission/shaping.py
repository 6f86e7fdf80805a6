"""Setpoint shaping: what a phase demands of the vehicles → the setpoints sent, in one place.

A phase says what it wants each tick as a :class:`Demand`: the formation's kinematics and,
while the payload hangs, the cable inputs the vehicles should pull with. :class:`SetpointShaper`
turns every demand into setpoints through the same pipeline, in this order: the kinematic
acceleration capped at PX4's limit, the cable pull, the payload trim's shift, the vehicles'
own drag. Positions NED (m) in the fleet's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation import px4
from groundstation.control import CableGeometry, Command, VehicleSetpoints, vehicle_setpoints
from groundstation.model import PayloadParams, model_for, rotation_body_to_ned


@dataclass(frozen=True, eq=False)
class Demand:
    """One tick's demand of a phase: `setpoints` (the formation's kinematics), the cable
    inputs `pull_u` the vehicles pull with at payload attitude `pull_euler_rad` (None: no
    pull), and whether the payload trim shifts the formation (`trimmed`)."""

    setpoints: VehicleSetpoints
    pull_u: np.ndarray | None = None
    pull_euler_rad: np.ndarray | None = None
    trimmed: bool = False


class PayloadTrim:
    """A slow integral of the payload's position error that shifts the whole formation:
    what the feedback through u (soft, by design: Q = I, R = 3I) leaves standing.

    PX4 vehicles hold their *estimated* positions; on PX4's SIH the estimates sit 0.1–0.4 m
    off the truth (GPS noise), so the true formation, and the payload under it, stands that
    far off the plan for as long as the error lasts. While hovering, the trim moves every
    vehicle setpoint by −∫ gain·(p_measured − p_reference) dt, at most `limit_m` in each axis,
    and holds still while the payload's position is not known; the plan is flown with it."""

    def __init__(self, gain_per_s: float = 0.4, limit_m: float = 0.5) -> None:
        self.gain_per_s = gain_per_s
        self.limit_m = limit_m
        self.offset_ned_m = np.zeros(3)
        self._last_s: float | None = None

    def update(self, now_s: float, position_error_ned_m: np.ndarray) -> np.ndarray:
        dt = 0.0 if self._last_s is None else min(now_s - self._last_s, 0.1)
        self._last_s = now_s
        if np.all(np.isfinite(position_error_ned_m)):
            step = self.offset_ned_m - self.gain_per_s * dt * position_error_ned_m
            self.offset_ned_m = np.clip(step, -self.limit_m, self.limit_m)
        return self.offset_ned_m

    def shifted(self, sp: VehicleSetpoints) -> VehicleSetpoints:
        return VehicleSetpoints(sp.pos_ned_m + self.offset_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2)


class SetpointShaper:
    """Demands → vehicle setpoints (see the module docstring), and the demands of a
    controller command or a hovering formation.

    `cable_pull`: add the acceleration that makes each vehicle pull its cable with the
    commanded tension (T·d / m_vehicle). Off when the payload is virtual: nothing pulls
    back on the vehicles, so the feed-forward would lift the payload by metres.
    `drag_n_per_mps`: each vehicle's own linear drag, fed forward on every setpoint: PX4
    feeds forward only the acceleration it is given and leaves drag to its velocity
    integrator, which lags a 5 s move by about half a metre on PX4's SIH airframe (1 N per
    m/s on 1 kg). `trim`: the payload trim, carried from HOVER to FOLLOW_TRAJ and back."""

    def __init__(
        self,
        params: PayloadParams,
        vehicle_mass_kg: float,
        cable_pull: bool,
        drag_n_per_mps: float = 0.0,
    ) -> None:
        self.params = params
        self.geometry = CableGeometry.from_params(params)
        self.vehicle_mass_kg = vehicle_mass_kg
        self.cable_pull = cable_pull
        self.drag_per_kg = drag_n_per_mps / vehicle_mass_kg
        self.trim = PayloadTrim()

    def shape(self, demand: Demand) -> VehicleSetpoints:
        """The setpoints sent for `demand`: capped, pulled, trimmed, drag fed forward."""
        sp = demand.setpoints
        cap = px4.MPC_ACC_HOR_MAX_MPS2
        acc = np.clip(sp.acc_ned_mps2, -cap, cap)
        if self.cable_pull and demand.pull_u is not None:
            forces = cable_forces_ned(self.params, demand.pull_u, demand.pull_euler_rad)
            acc = acc + forces / self.vehicle_mass_kg
        pos = sp.pos_ned_m + self.trim.offset_ned_m if demand.trimmed else sp.pos_ned_m
        return VehicleSetpoints(pos, sp.vel_ned_mps, acc + self.drag_per_kg * sp.vel_ned_mps)

    def controlled(self, cmd: Command) -> Demand:
        """The cable geometry of the commanded u placed on the *reference* payload pose,
        moving with the reference's own rates, each vehicle pulling its cable with the
        commanded tension, the formation trimmed.

        The feedback reaches the vehicles only through u (cable directions and tensions).
        Placing the vehicles on the measured pose feeds the payload's swing straight back
        through 2 m lever arms; against PX4's position loops in the mock that diverged within
        a second. Feeding forward the feedback's own rates (the controller's predicted ẋ, u̇,
        ü) excited the payload's bounce on its cables: one hover went from 0.004 to 2.9 N²
        true tension variance and 1 to 35 W power spread. A `shaped` command's rates are its
        shaping filter's, smooth: those are fed forward.
        """
        rates = (cmd.u_rate, cmd.u_accel) if cmd.shaped else (cmd.u_rate_ref, np.zeros_like(cmd.u))
        sp = vehicle_setpoints(self.geometry, cmd.x_ref, cmd.x_rate_ref, cmd.u, *rates)
        return Demand(sp, cmd.u, cmd.x_ref[3:6], trimmed=True)

    def hover_pulled(self, sp: VehicleSetpoints, yaw_rad: float) -> Demand:
        """A formation's setpoints with the hover tensions pulled (payload level)."""
        return Demand(sp, self.params.hover_input(), np.array([0.0, 0.0, yaw_rad]))


def cable_forces_ned(params: PayloadParams, u: np.ndarray, euler_rad: np.ndarray) -> np.ndarray:
    """Cable forces on the payload (n, 3) in NED for input u and payload attitude Ω, direction
    payload → vehicle: what each vehicle must pull with.

    PX4 turns an acceleration feed-forward into thrust; without the pull the cable is held
    only by the position loop's error and integrator, so the vehicles sag toward the payload
    and the commanded tensions never appear."""
    rot = rotation_body_to_ned(np.asarray(euler_rad, dtype=float))
    return model_for(params).cable_forces_body(u) @ rot.T
