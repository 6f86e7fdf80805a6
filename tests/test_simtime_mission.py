"""The hardware mission's default script in simulated time: preflight, arming, take-off and
the payload's settle, HOVER, FOLLOW_TRAJ, HOVER, LANDING to disarmed on the ground.

Flown once; the payload's tracking error over FOLLOW_TRAJ (max, rms) is held to the hardware
mission's bounds (`tests/simtime_support.TRACKING_BOUNDS_M`), B reached and the payload back
within 0.45 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.mission.machine import State
from groundstation.mission.records import EventKind
from tests.simtime_support import (
    PERIOD_S,
    TRACKING_BOUNDS_M,
    assert_all_down_and_disarmed,
    events,
    first_event,
    fly,
    ticks,
    transitions,
)

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

PREARM_STREAM_S = 1.2  # RunnerConfig.prearm_stream_s
ACK_MAX_S = 0.05  # four commands at once through the in-process links and MAVSDK's rules


@pytest.fixture(scope="module")
def flight():
    return fly()


def test_the_flight_lands_through_every_phase(flight):
    assert flight.result.ok, flight.result
    assert flight.result.reason == "landed"
    assert transitions(flight.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]
    assert flight.result.late_ticks == 0 and flight.result.unreachable == ()


def test_ticks_run_exactly_on_their_schedule_in_simulated_time(flight):
    all_ticks = ticks(flight.records)
    assert max(abs(t.late_s) for t in all_ticks) < 1e-9  # on time but for float rounding
    scheduled = np.array([t.scheduled_s for t in all_ticks])
    assert np.allclose(np.diff(scheduled), PERIOD_S, atol=1e-9)
    assert [t.index for t in all_ticks] == list(range(len(all_ticks)))


def test_preflight_passes_every_check(flight):
    preflight = flight.result.preflight
    assert preflight.ok
    assert [c.name for c in preflight.checks] == [
        "plan model",
        "parameters",
        "links",
        "sources",
        "disarmed",
        "health",
        "batteries",
        "payload estimate",
    ]
    assert "88 parameters as in the files" in preflight.checks[1].reason


def test_arming_and_offboard_are_acknowledged_within_milliseconds(flight):
    take_off = first_event(flight.records, "GROUND → TAKE_OFF", EventKind.TRANSITION)
    arm = first_event(flight.records, "arm: all four ok", EventKind.ACTION)
    offboard = first_event(flight.records, "offboard: all four ok", EventKind.ACTION)
    arm_s = arm.t_mono_s - take_off.t_mono_s - PREARM_STREAM_S
    assert 0.0 < arm_s <= ACK_MAX_S, arm_s
    assert 0.0 < offboard.t_mono_s - arm.t_mono_s <= ACK_MAX_S


def test_take_off_lifts_the_payload_and_waits_for_it_to_settle(flight):
    lifted = first_event(flight.records, "payload lifted")
    assert lifted.ok and "settled after" in lifted.text, lifted.text
    height_m = float(lifted.text.split("lifted ")[1].split(" m")[0])
    assert 0.4 <= height_m <= 0.6, lifted.text
    hover = ticks(flight.records, State.HOVER)[:50]
    hold = hover[0].command.x_ref[0:3]
    payload = np.array([t.snapshot.payload.pos_ned_m for t in hover])
    assert np.max(np.linalg.norm(payload - hold, axis=1)) < 0.3  # half the tracking bound
    assert all(v.armed and v.flight_mode == "OFFBOARD" for t in hover for v in t.snapshot.vehicles)


def test_follow_tracks_the_whole_plan_within_bounds(flight):
    follow = ticks(flight.records, State.FOLLOW_TRAJ)
    assert follow[-1].plan_time_s >= 10.5 - PERIOD_S
    assert len(follow) >= 10.5 * 50 - 1  # every tick, none skipped
    errors = np.array([t.command.position_error_m for t in follow])
    max_bound, rms_bound = TRACKING_BOUNDS_M["ldp"]
    assert errors.max() <= max_bound, errors.max()
    assert np.sqrt(np.mean(errors**2)) <= rms_bound
    assert flight.result.max_tracking_error_m == pytest.approx(errors.max())
    origin = follow[0].command.x_ref[0:3]
    pos = np.array([t.snapshot.payload.pos_ned_m for t in follow])
    b_ned = origin + np.array([1.5, 1.8, -0.9])
    assert np.min(np.linalg.norm(pos - b_ned, axis=1)) < 0.45
    assert np.linalg.norm(pos[-1] - origin) < 0.45


def test_landing_disarms_every_vehicle_on_the_ground(flight):
    disarmed = events(flight.records, EventKind.INFO, "disarmed on the ground")
    assert sorted(e.text.split(":")[0] for e in disarmed) == [f"vehicle{i}" for i in (1, 2, 3, 4)]
    landed = first_event(flight.records, "LANDED from runner")
    assert all(e.t_mono_s <= landed.t_mono_s for e in disarmed)
    assert not events(flight.records, containing="refused")
    assert not events(flight.records, containing="PX4's Land")
    truth = flight.truth
    assert_all_down_and_disarmed(truth)
    assert {v["disarm_reason"] for v in truth["vehicles"]} == {"Disarmed by external command"}
    assert truth["payload"]["pos_ned_m"][2] > -0.2  # resting on the ground
