"""Table 5's power spread on the mock, by design, controller and vehicles, and where it comes from.

    .venv/bin/python scripts/power_spread.py [--vehicles ideal px4] [--crossed]

Flies the hardware mission in simulated time (`groundstation.simtime`), recorded, for each
kind of mock vehicle (`ideal`; `px4`: the PX4-like attitude loop), design (`paper`,
`vehicles`) and controller (`ldp` on the optimal plan, `baseline` on its initial guess), and
prints per flight, over FOLLOW_TRAJ:

- the report's figures: power spread (`avg_power_std_w`, the std of power across the
  vehicles, averaged), commanded tension variance, total power;
- the payload's error (max, rms) and the worst cable's sector-angle swing (deg);
- the spread across the vehicles of each one's thrust along itself, split into the part
  that accelerates the vehicle (m·a, "motion") and the part its cable pulls ("cable"),
  from the world's truth at every physics step.

Then each reference's own spread: the thrust each vehicle would need flying the reference
exactly (m(a − g) + cable force + drag, through the mock's rotor power model).
`--crossed` adds ldp on the initial guess and the baseline on the optimal plan (the
controllers' factory given the other reference), vehicles design.
"""

from __future__ import annotations

import argparse
import functools
import tempfile
from pathlib import Path

import numpy as np

import groundstation.mission.controllers as flight_controllers
from groundstation.control.factory import controller_for_plan, reference_of
from groundstation.control.kinematics import CableGeometry, vehicle_setpoints
from groundstation.control.swing import sector_swing
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import TickRecord
from groundstation.mission.script import load_script
from groundstation.mission.shaping import cable_forces_ned
from groundstation.mock.battery import electrical_power_w
from groundstation.mock.physics import PX4_LIKE_VEHICLE, VehicleParams
from groundstation.model import GRAVITY_MPS2
from groundstation.report.cli import report_for
from groundstation.simtime.flight import fly_simulated, load_inputs, world_for

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
VEHICLES = {"ideal": VehicleParams(), "px4": PX4_LIKE_VEHICLE}
DEFAULT_REFERENCE = {"ldp": "optimal", "baseline": "initial"}


def fly(kind: str, design: str, controller: str, reference: str) -> dict:
    """One recorded flight; its figures over FOLLOW_TRAJ."""
    config, plan = load_inputs(FLEET, PLAN)
    world = world_for(config, vehicle=VEHICLES[kind])
    truth: list[tuple] = []  # (t, vehicle pos, vel, thrust NED, payload x) per physics step
    physics_step = world.step

    def recorded_step() -> None:
        physics_step()
        s = world.physics.state
        truth.append(
            (world.sim_s, s.veh_pos_ned_m, s.veh_vel_ned_mps, s.veh_thrust_ned_n, s.payload_x)
        )

    world.step = recorded_step
    flight_controllers.controller_for_plan = functools.partial(
        controller_for_plan, reference=reference
    )
    log_dir = Path(tempfile.mkdtemp(prefix="power-spread-"))
    recorder, on_record = open_flight_log(log_dir, plan, PLAN, controller, config, 50.0)
    try:
        flight = fly_simulated(
            config,
            plan,
            load_script(None),
            RunnerConfig(controller=controller, design=design),
            listeners=[on_record],
            recorder=recorder,
            world=world,
        )
    finally:
        recorder.close()
        flight_controllers.controller_for_plan = controller_for_plan
    assert flight.result.ok, flight.result
    figures = report_for(str(recorder.path), False, 0.02).figures
    ticks = [r for r in flight.records if isinstance(r, TickRecord) and r.command is not None]
    follow = [t for t in ticks if t.state is State.FOLLOW_TRAJ]
    error_m = np.array([t.command.position_error_m for t in follow])
    after = [  # the measure: FOLLOW_TRAJ and the HOVER after it
        t
        for t in ticks
        if t.state in (State.FOLLOW_TRAJ, State.HOVER) and t.scheduled_s >= follow[0].scheduled_s
    ]
    swing = sector_swing(np.array([t.command.betas_rad for t in after]), 50.0)
    t0_s, t1_s = follow[0].scheduled_s, follow[-1].scheduled_s
    motion_n, cable_n = thrust_parts(world, [s for s in truth if t0_s <= s[0] <= t1_s])
    return {
        "spread_w": figures.avg_power_std_w,
        "tension_var_n2": figures.avg_tension_variance_n2,
        "total_w": figures.avg_total_power_w,
        "max_m": float(error_m.max()),
        "rms_m": float(np.sqrt(np.mean(error_m**2))),
        "swing_deg": float(max(swing.spread_deg)),
        "motion_n": motion_n,
        "cable_n": cable_n,
    }


def thrust_parts(world, truth: list[tuple]) -> tuple[float, float]:
    """The spread across the vehicles (std, averaged over time, N) of each one's thrust along
    itself that accelerates it (thrust − weight − cable − drag) and that its cable pulls."""
    physics = world.physics
    vehicle = physics.vehicle
    weight = np.array([0.0, 0.0, -vehicle.mass_kg * GRAVITY_MPS2])
    motion, cable = [], []
    for _, pos, vel, thrust, x in truth:
        tension, unit, _ = physics.cable_state(pos, vel, x)
        pull = tension[:, None] * unit
        along = thrust / np.linalg.norm(thrust, axis=1)[:, None]
        accel = thrust - weight - pull - vehicle.drag_ns_per_m * vel
        motion.append(np.einsum("ij,ij->i", along, accel).std())
        cable.append(np.einsum("ij,ij->i", along, pull).std())
    return float(np.mean(motion)), float(np.mean(cable))


def reference_spread(reference: str) -> tuple[float, float]:
    """(power spread W, thrust spread N) of the vehicles flying `reference` exactly, on the
    ideal mock vehicles."""
    config, plan = load_inputs(FLEET, PLAN)
    world = world_for(config)
    vehicle, rotor = world.physics.vehicle, world.rotor
    traj = reference_of(plan, reference)
    geometry = CableGeometry.from_params(plan.params)
    t_s = np.linspace(traj.t0_s, traj.tf_s, 1001)
    x, x_rate, u, u_rate = (
        traj.state(t_s),
        traj.state_rate(t_s),
        traj.input(t_s),
        traj.input_rate(t_s),
    )
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    power_std, thrust_std = [], []
    for k in range(len(t_s)):
        sp = vehicle_setpoints(geometry, x[k], x_rate[k], u[k], u_rate[k], np.zeros_like(u[k]))
        thrust = (
            vehicle.mass_kg * (sp.acc_ned_mps2 - gravity)
            + cable_forces_ned(plan.params, u[k], x[k, 3:6])
            + vehicle.drag_ns_per_m * sp.vel_ned_mps
        )
        magnitude = np.linalg.norm(thrust, axis=1)
        power_std.append(np.std([electrical_power_w(f, True, rotor) for f in magnitude]))
        thrust_std.append(magnitude.std())
    return float(np.mean(power_std)), float(np.mean(thrust_std))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vehicles", nargs="+", choices=sorted(VEHICLES), default=["ideal", "px4"])
    ap.add_argument(
        "--crossed", action="store_true", help="also each controller on the other's reference"
    )
    args = ap.parse_args()
    runs = [
        (kind, design, controller, DEFAULT_REFERENCE[controller])
        for kind in args.vehicles
        for design in ("paper", "vehicles")
        for controller in ("ldp", "baseline")
    ]
    if args.crossed:
        runs += [
            (kind, "vehicles", controller, reference)
            for kind in args.vehicles
            for controller, reference in (("ldp", "initial"), ("baseline", "optimal"))
        ]
    print(
        "vehicles design   controller reference | spread W  tvar N²  total W | max m  rms m "
        "swing° | motion N cable N"
    )
    for kind, design, controller, reference in runs:
        f = fly(kind, design, controller, reference)
        print(
            f"{kind:8s} {design:8s} {controller:10s} {reference:9s} | {f['spread_w']:8.2f} "
            f"{f['tension_var_n2']:8.4f} {f['total_w']:7.1f} | {f['max_m']:.3f} {f['rms_m']:.3f} "
            f"{f['swing_deg']:6.2f} | {f['motion_n']:8.3f} {f['cable_n']:7.3f}",
            flush=True,
        )
    for reference in ("optimal", "initial"):
        power_w, thrust_n = reference_spread(reference)
        print(f"the {reference} reference flown exactly: {power_w:.2f} W, thrust {thrust_n:.3f} N")


if __name__ == "__main__":
    main()
