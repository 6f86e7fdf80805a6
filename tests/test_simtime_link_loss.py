"""A vehicle's link cut in FOLLOW_TRAJ, in simulated time: SAFETY within the link timeout
plus two ticks of its last message, the SAFETY hold until its own offboard-loss Land starts
(its last message + COM_OF_LOSS_T), then the others down together and disarmed; the lost
one lands by PX4's failsafe (COM_OBL_RC_ACT = 4: Land) and is left to it.
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.mission.machine import State
from tests.simtime_support import (
    PERIOD_S,
    assert_all_down_and_disarmed,
    events,
    first_event,
    fly,
    ticks,
    transitions,
)

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

LINK_TIMEOUT_S = 0.5  # missions/fleet.toml
OFFBOARD_LOSS_S = 1.0  # COM_OF_LOSS_T


@pytest.fixture(scope="module")
def flight():
    return fly(faults=["link-loss:vehicle=2,at=FOLLOW_TRAJ+1.5"])


def test_the_lost_vehicle_is_safety_within_the_link_timeout(flight):
    result = flight.result
    assert not result.ok and result.reason == "landed in SAFETY"
    assert result.unreachable == ("vehicle2",)
    assert "vehicle2" in result.safety_reasons[0] and "silent" in result.safety_reasons[0]
    assert transitions(flight.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.SAFETY,
        State.GROUND,
    ]
    follow = ticks(flight.records, State.FOLLOW_TRAJ)
    assert 1.5 <= follow[-1].plan_time_s <= 1.5 + LINK_TIMEOUT_S + 2 * PERIOD_S
    first_safety = ticks(flight.records, State.SAFETY)[0]
    reaction_s = first_safety.snapshot.vehicles[1].heard_age_s
    assert LINK_TIMEOUT_S <= reaction_s <= LINK_TIMEOUT_S + 2 * PERIOD_S, reaction_s
    assert all(v.link_alive for k, v in enumerate(first_safety.snapshot.vehicles) if k != 1)


def test_safety_holds_until_the_lost_vehicles_offboard_loss_then_descends(flight):
    safety = ticks(flight.records, State.SAFETY)
    t0 = safety[0].scheduled_s
    hold_s = OFFBOARD_LOSS_S - safety[0].snapshot.vehicles[1].heard_age_s
    said = first_event(flight.records, "SAFETY: holding here for")
    assert f"for {hold_s:.2f} s" in said.text, (said.text, hold_s)
    holding = [t for t in safety if t.scheduled_s < t0 + hold_s - 1e-6]
    setpoints = np.array([t.setpoints.pos_ned_m for t in holding])
    assert np.allclose(setpoints, setpoints[0])  # held where SAFETY found them
    descent = [t for t in safety if t0 + hold_s + 0.2 <= t.scheduled_s <= t0 + hold_s + 1.2]
    z = np.array([t.setpoints.pos_ned_m[:, 2] for t in descent])
    dt = descent[-1].scheduled_s - descent[0].scheduled_s
    rate = (z[-1] - z[0]) / dt
    assert rate[[0, 2, 3]] == pytest.approx(0.5, abs=0.05)  # down at descent_speed_mps


def test_the_others_land_and_disarm_and_the_lost_one_lands_by_px4s_failsafe(flight):
    disarmed = events(flight.records, containing="disarmed on the ground")
    assert sorted(e.text.split(":")[0] for e in disarmed) == ["vehicle1", "vehicle3", "vehicle4"]
    assert_all_down_and_disarmed(flight.truth)
    lost = flight.truth["vehicles"][1]
    assert lost["mode"] == "LAND"  # PX4 offboard-loss action COM_OBL_RC_ACT = 4
    assert lost["disarm_reason"] == "Disarmed by landing"  # PX4's own, after its Land
    others = [v for k, v in enumerate(flight.truth["vehicles"]) if k != 1]
    assert all(v["mode"] != "LAND" for v in others)
    assert all(v["disarm_reason"] == "Disarmed by external command" for v in others)
