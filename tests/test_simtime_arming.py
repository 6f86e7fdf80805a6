"""A vehicle refusing to arm once the take-off has passed its preflight, in simulated time:
the take-off ends on the ground naming the vehicle and PX4's reason, every vehicle is sent
a disarm, and none is left armed or off the ground."""

from __future__ import annotations

import pytest

from groundstation.mission.machine import State
from groundstation.mission.records import EventKind
from tests.simtime_support import events, first_event, fly, ticks, transitions

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone


@pytest.fixture(scope="module")
def flight():
    return fly(faults=["arm-refuse:vehicle=3,at=TAKE_OFF"])


def test_refused_arming_leaves_nobody_armed(flight):
    result = flight.result
    assert not result.ok and result.final_state is State.GROUND
    assert result.reason == "arming refused" and result.preflight.ok
    assert transitions(flight.records) == [State.TAKE_OFF, State.GROUND]
    arm = first_event(flight.records, "arm: vehicle3", EventKind.ACTION)
    assert not arm.ok
    assert "COMMAND_DENIED" in arm.text and "Arming denied" in arm.text, arm.text
    assert not events(flight.records, EventKind.ACTION, "offboard")  # not asked for
    disarm = first_event(flight.records, "disarm: all four ok", EventKind.ACTION)
    assert disarm.t_mono_s - arm.t_mono_s < 0.05
    assert all(not v["armed"] for v in flight.truth["vehicles"])
    assert all(v["pos_ned_m"][2] > -0.05 for v in flight.truth["vehicles"])
    assert flight.truth["vehicles"][2]["disarm_reason"] == ""  # never armed
    assert all(t.snapshot.payload.pos_ned_m[2] > -0.2 for t in ticks(flight.records))
