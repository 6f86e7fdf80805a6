"""The mock's PX4-like vehicles (`--dynamics px4`): the estimate lags the state by the
estimator delay; one vehicle's steps, flown by `groundstation response` in simulated time,
rise and overshoot within 20 % of PX4's on the multilift physics; and on them the hardware
mission shows the limit cycle PX4 shows (the paper design's sector angles swinging at
1.3–1.5 Hz, the payload's error several times the ideal vehicles'), which the vehicles design
does not."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.control.swing import sector_swing
from groundstation.fleet.config import load_fleet
from groundstation.fleet.params import apply_fleet
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.script import load_script
from groundstation.mock import cli as mock_cli
from groundstation.mock.physics import (
    CORD_STIFFNESS_NPM,
    PX4_LIKE_VEHICLE,
    VEHICLE_DYNAMICS,
    CableParams,
    MultiliftPhysics,
    VehicleCommand,
    VehicleParams,
)
from groundstation.mock.world import MockWorld, WorldConfig
from groundstation.response import cli as response_cli
from groundstation.response.analysis import analyse
from groundstation.response.flight import fly_response
from groundstation.simtime.fleet import SimFleet
from groundstation.simtime.flight import fly_simulated, load_inputs, world_for
from groundstation.simtime.loop import VirtualClock, VirtualTimeLoop
from tests.simtime_support import FLEET, PLAN, ticks

# `groundstation response --sitl --sitl-physics multilift` with these flags, 2026-12-21
# (docs/DECISIONS.md, the vehicles' response): rise 10–90 % (s) and overshoot (%), median of
# four steps; the overshoot's own spread over those steps was 0.2–1.1 % down
BIG_STEPS = "--hover-height 3 --step 1.0 --step-down -0.5 --chirp-amplitude 0.5"
BIG_STEPS += " --chirp-acceleration 3 --axes north,down"
PX4_ON_MULTILIFT = {"north": (1.42, 2.2), "down": (1.50, 0.4)}


def test_the_estimate_is_the_state_the_estimator_delay_ago():
    physics = MultiliftPhysics(1, None, PX4_LIKE_VEHICLE)
    delay = PX4_LIKE_VEHICLE.attitude_loop.estimator_delay_s
    hover = VehicleCommand(armed=True, pos_ned_m=(0.0, 0.0, -2.0))
    history = []
    for _ in range(1500):
        physics.step([hover])
        history.append(physics.state.veh_pos_ned_m[0].copy())
    lag_steps = round(delay / physics.dt_s)
    seen, _ = physics.estimate()
    np.testing.assert_allclose(seen[0], history[-1 - lag_steps], atol=1e-12)
    assert np.linalg.norm(seen[0] - history[-1]) > 1e-4  # still climbing: it differs
    ideal = MultiliftPhysics(1, None, VehicleParams())
    ideal.step([hover])
    assert ideal.estimate()[0] is ideal.state.veh_pos_ned_m


@given(value=st.sampled_from(["ideal", "px4"]) | st.text(max_size=8))
def test_the_dynamics_flag_takes_ideal_or_px4_and_nothing_else(value):
    parser = argparse.ArgumentParser(prog="groundstation mock")
    mock_cli.add_arguments(parser)
    if value in VEHICLE_DYNAMICS:
        assert parser.parse_args([f"--dynamics={value}"]).dynamics == value
        return
    err = io.StringIO()
    with pytest.raises(SystemExit) as exc, contextlib.redirect_stderr(err):
        parser.parse_args([f"--dynamics={value}"])
    assert exc.value.code == 2 and "--dynamics" in err.getvalue(), err.getvalue()
    assert "ideal" in err.getvalue() and "px4" in err.getvalue()  # what is allowed


def _response(vehicle: VehicleParams):
    parser = argparse.ArgumentParser()
    response_cli.add_arguments(parser)
    args = parser.parse_args(["--mock", *BIG_STEPS.split()])
    tests = response_cli.axis_tests(args)

    async def flight():
        config = response_cli.one_vehicle(load_fleet(FLEET), 1)
        world = MockWorld(WorldConfig((1,), None, vehicle=vehicle))
        clock = VirtualClock(asyncio.get_running_loop())
        fleet = await SimFleet.connect(config, world, clock, payload=False)
        try:
            await apply_fleet(fleet)
            vehicle_link = fleet.vehicles[0]
            stop = asyncio.Event()
            return await fly_response(
                vehicle_link, clock, tests, args.hover_height, 50.0, 0.5, stop, lambda _: None
            )
        finally:
            fleet.close()

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return {r.test.axis: analyse(r) for r in runner.run(flight())}


def test_px4_like_steps_rise_and_overshoot_as_px4_on_the_multilift_physics():
    results = _response(PX4_LIKE_VEHICLE)
    for axis, (rise_s, overshoot_pct) in PX4_ON_MULTILIFT.items():
        result = results[axis]
        assert len(result.steps) == 4, result
        assert result.rise_time_s == pytest.approx(rise_s, rel=0.2), (axis, result)
        # PX4's down overshoot (0.4 %) is within its own step-to-step spread of nothing
        allowed = max(0.2 * overshoot_pct, 0.7)
        assert abs(result.overshoot_percent - overshoot_pct) <= allowed, (axis, result)
    # the steps' fitted delay is PX4's order (0.08–0.10 s horizontally), the ideal's is not
    assert 0.04 <= results["north"].step_fit.model.delay_s <= 0.12, results["north"]


def _mission(controller: str, design: str, vehicle: VehicleParams, faults=(), cable=None) -> dict:
    config, plan = load_inputs(FLEET, PLAN)
    flight = fly_simulated(
        config,
        plan,
        load_script(None),
        RunnerConfig(controller=controller, design=design),
        world=world_for(config, faults, vehicle=vehicle, cable=cable),
    )
    assert flight.result.ok, flight.result
    follow = ticks(flight.records, State.FOLLOW_TRAJ)
    errors = np.array([t.command.position_error_m for t in follow])
    after = [
        t
        for t in ticks(flight.records)
        if t.state in (State.FOLLOW_TRAJ, State.HOVER) and t.scheduled_s >= follow[0].scheduled_s
    ]
    swing = sector_swing(np.array([t.command.betas_rad for t in after]), 50.0)
    worst = int(np.argmax(swing.spread_deg))
    attitude_error = [t.snapshot.payload.state[3:6] - t.command.x_ref[3:6] for t in follow]
    return {
        "attitude_std_deg": np.degrees(np.std(attitude_error, axis=0)),
        "max_m": float(errors.max()),
        "rms_m": float(np.sqrt(np.mean(errors**2))),
        "swing_deg": swing.spread_deg[worst],
        "peak_hz": swing.peak_hz[worst],
        "peak_ratio": swing.peak_ratio[worst],
    }


@pytest.mark.alone  # CPU-bound for seconds: beside a real-time flight it starves it
def test_px4_like_vehicles_show_the_limit_cycle_and_the_vehicles_design_does_not():
    ideal = _mission("ldp", "paper", VehicleParams())
    paper = _mission("ldp", "paper", PX4_LIKE_VEHICLE)
    # the paper design's swing, and on PX4-like vehicles the payload error it brings
    for flight in (ideal, paper):
        assert flight["swing_deg"] > 3.0 and 1.2 <= flight["peak_hz"] <= 2.0, flight
        assert flight["peak_ratio"] > 10.0, flight
    assert paper["max_m"] > 2.0 * ideal["max_m"], (paper, ideal)
    assert paper["max_m"] > 0.05, paper
    for controller in ("ldp", "baseline"):
        vehicles = _mission(controller, "vehicles", PX4_LIKE_VEHICLE)
        assert vehicles["swing_deg"] <= 3.0, (controller, vehicles)
        assert vehicles["max_m"] <= 0.10 and vehicles["rms_m"] <= 0.05, (controller, vehicles)


@pytest.mark.alone  # CPU-bound for seconds: beside a real-time flight it starves it
def test_the_vehicles_design_keeps_off_the_payload_yaw_with_its_estimate_50_ms_late():
    """PX4 on the multilift physics rang the payload's yaw under the vehicles design's
    earlier weights (6.2° std, 0.34 m); so did these vehicles with the loop delayed, e.g.
    the payload's ODOMETRY 50 ms late (6.5°, 0.14 m). The weights now keep the yaw still
    and the error in bounds."""
    late = _mission("ldp", "vehicles", PX4_LIKE_VEHICLE, ["latency:value=50,vehicle=100"])
    assert late["attitude_std_deg"][2] < 1.5, late
    assert late["max_m"] <= 0.10 and late["rms_m"] <= 0.05 and late["swing_deg"] <= 3.0, late


@pytest.mark.alone  # CPU-bound for seconds: beside a real-time flight it starves it
@pytest.mark.parametrize("cord", sorted(CORD_STIFFNESS_NPM))
def test_the_vehicles_design_holds_the_bounds_on_cables_as_stiff_as_real_cords(cord):
    """The mock's 500 N/m is a modelling choice; cords of the paper's kind are 8–27 times as
    stiff. The controllers' model has rigid cables: they must not need the stretch."""
    cable = CableParams(stiffness_npm=CORD_STIFFNESS_NPM[cord])
    for controller in ("ldp", "baseline"):
        flight = _mission(controller, "vehicles", PX4_LIKE_VEHICLE, cable=cable)
        assert flight["max_m"] <= 0.10 and flight["rms_m"] <= 0.05, (controller, flight)
        assert flight["swing_deg"] <= 3.0, (controller, flight)
