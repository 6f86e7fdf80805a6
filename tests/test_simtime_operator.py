"""How the operator's script ends a flight, in simulated time, each a flight of the hardware
mission: a script that ends in LAND just lands; one that ends in the air is SAFETY, flown
down through a 0.7 s glitch of every link (shorter than COM_OF_LOSS_T: the vehicles stay in
offboard and the runner waits for them); a confirmed KILL in HOVER drops all four disarmed,
the confirmation timed between the operator's two presses, not their arrivals.

The outcomes the real-time mock flights asserted (`tests/test_fly_mock.py`), and more.
"""

from __future__ import annotations

import re

import pytest

from groundstation.mission.machine import KILL_CONFIRM_WINDOW_S, Event, State
from groundstation.mission.records import EventKind
from groundstation.simtime.flight import ExternalEvent
from tests.simtime_support import (
    assert_all_down_and_disarmed,
    events,
    first_event,
    fly,
    ticks,
    transitions,
)

# CPU-bound for seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

ACK_MAX_S = 0.05  # four commands at once through the in-process links


@pytest.fixture(scope="module")
def lands():
    return fly("TAKE_OFF\nwait HOVER\nsleep 1\nLAND\n")


def test_a_script_that_ends_in_land_just_lands(lands):
    result = lands.result
    assert result.ok and result.reason == "landed" and result.safety_reasons == ()
    assert transitions(lands.records) == [State.TAKE_OFF, State.HOVER, State.LANDING, State.GROUND]
    disarmed = events(lands.records, EventKind.INFO, "disarmed on the ground")
    assert sorted(e.text.split(":")[0] for e in disarmed) == [f"vehicle{i}" for i in (1, 2, 3, 4)]
    assert_all_down_and_disarmed(lands.truth)


@pytest.fixture(scope="module")
def ends_in_the_air():
    return fly("TAKE_OFF\nwait HOVER\nsleep 1\n", faults=["link-loss:at=SAFETY+1.5,duration=0.7"])


def test_a_script_that_ends_in_the_air_lands_by_safety_through_a_glitch_of_every_link(
    ends_in_the_air,
):
    result = ends_in_the_air.result
    assert not result.ok and result.reason == "landed in SAFETY"
    assert result.safety_reasons == ("SAFETY from script",)
    assert result.unreachable == ()
    assert transitions(ends_in_the_air.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.SAFETY,
        State.GROUND,
    ]
    lost = {
        re.search(r"vehicle\d", e.text)[0]
        for e in events(ends_in_the_air.records)
        if e.text.startswith("LINK_LOST")
    }
    assert lost == {f"vehicle{i}" for i in (1, 2, 3, 4)}, lost
    safety = first_event(ends_in_the_air.records, "SAFETY from script", EventKind.COMMAND)
    glitch = [
        t
        for t in ticks(ends_in_the_air.records, State.SAFETY)
        if not any(v.link_alive for v in t.snapshot.vehicles)
    ]
    assert glitch and glitch[0].scheduled_s >= safety.t_mono_s + 1.5  # the fault's own time
    landed_at = ticks(ends_in_the_air.records)[-1].snapshot
    assert all(not v.armed and v.link_alive for v in landed_at.vehicles), landed_at
    disarmed = events(ends_in_the_air.records, EventKind.INFO, "disarmed on the ground")
    assert len(disarmed) == 4  # the ground station disarmed every one itself
    truth = ends_in_the_air.truth
    assert all(v["mode"] != "LAND" and v["failsafe"] is None for v in truth["vehicles"])
    assert_all_down_and_disarmed(truth)


@pytest.fixture(scope="module")
def killed():
    """Two KILLs 3.5 s apart (the second a new request), then a third pressed 0.5 s after
    the second that reaches the runner 3.5 s late: 4 s after the second, it confirms."""
    late = ExternalEvent(State.HOVER, 8.5, Event.KILL, "keyboard", late_s=3.5)
    script = "TAKE_OFF\nwait HOVER\nsleep 1\nKILL\nsleep 3.5\nKILL\nsleep 9\n"
    return fly(script, externals=[late])


def test_kill_in_hover_drops_all_four_disarmed(killed):
    result = killed.result
    assert not result.ok and result.final_state is State.GROUND
    assert result.reason == "killed by the operator"
    assert transitions(killed.records) == [State.TAKE_OFF, State.HOVER, State.GROUND]
    kills = [e for e in events(killed.records, EventKind.COMMAND) if e.text.startswith("KILL")]
    assert [k.source for k in kills] == ["script", "script", "keyboard"]
    assert ["kill requested" in k.text for k in kills] == [True, True, False]
    assert "kill confirmed" in kills[2].text
    assert kills[1].t_mono_s - kills[0].t_mono_s == pytest.approx(3.5, abs=0.03)
    assert kills[2].t_mono_s - kills[1].t_mono_s == pytest.approx(4.0, abs=0.03)  # arrivals
    assert kills[2].t_mono_s - kills[1].t_mono_s > KILL_CONFIRM_WINDOW_S
    (action,) = [e for e in events(killed.records, EventKind.ACTION) if e.text.startswith("kill:")]
    assert action.ok and action.text == "kill: all four ok"
    assert 0.0 <= action.t_mono_s - kills[2].t_mono_s < ACK_MAX_S  # four force-disarms ACKed
    assert ticks(killed.records)[-1].setpoints is None  # no setpoint after the kill
    truth = killed.truth
    assert_all_down_and_disarmed(truth)  # fell from the hover: no thrust once disarmed
    assert {v["disarm_reason"] for v in truth["vehicles"]} == {
        "Disarmed by external command (kill)"
    }
