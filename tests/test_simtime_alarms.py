"""The monitors', the runner's and the operator side's alarms in simulated time, each a flight
of the default script: the payload estimate gone stale in FOLLOW_TRAJ (its link cut), the
gamepad lost in HOVER (GAMEPAD_LOST from the gamepad's reader), a critically low battery in
HOVER (the mock's battery-low fault), the hover's control tick failing every tick. Each is
SAFETY: a hold of COM_OF_LOSS_T with every link alive, then down together, disarmed, landed
in SAFETY; none reaches PX4's own failsafes. The outcomes asserted by the real-time flights
(`tests/test_fly_mock.py`, `tests/test_tui_gamepad.py`), and more.
"""

from __future__ import annotations

import pytest

from groundstation.mission.machine import Event, State
from groundstation.mission.records import EventKind
from groundstation.mission.shaping import SetpointShaper
from groundstation.simtime.flight import ExternalEvent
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

PAYLOAD_STALE_S = 0.5  # missions/fleet.toml
OFFBOARD_LOSS_S = 1.0


def _lands_in_safety(flight, before: list[State]) -> None:
    result = flight.result
    assert not result.ok and result.reason == "landed in SAFETY"
    assert transitions(flight.records) == [*before, State.SAFETY, State.GROUND]
    first_event(flight.records, f"SAFETY: holding here for {OFFBOARD_LOSS_S:.2f} s")
    disarmed = events(flight.records, EventKind.INFO, "disarmed on the ground")
    assert sorted(e.text.split(":")[0] for e in disarmed) == [f"vehicle{i}" for i in (1, 2, 3, 4)]
    assert result.unreachable == ()
    assert all(
        v.link_alive for t in ticks(flight.records, State.SAFETY) for v in t.snapshot.vehicles
    )
    assert_all_down_and_disarmed(flight.truth)
    assert all(v["mode"] != "LAND" and v["failsafe"] is None for v in flight.truth["vehicles"])
    assert flight.truth["payload"]["pos_ned_m"][2] > -0.2


@pytest.fixture(scope="module")
def stale_payload():
    return fly(faults=["link-loss:vehicle=100,at=FOLLOW_TRAJ+1"])


def test_a_stale_payload_estimate_is_safety(stale_payload):
    _lands_in_safety(stale_payload, [State.TAKE_OFF, State.HOVER, State.FOLLOW_TRAJ])
    alarm = first_event(stale_payload.records, "PAYLOAD_STALE from monitor", EventKind.ALARM)
    assert alarm.outcome.before is State.FOLLOW_TRAJ
    assert "payload estimate" in stale_payload.result.safety_reasons[0]
    age_s = ticks(stale_payload.records, State.SAFETY)[0].snapshot.payload.age_s
    assert PAYLOAD_STALE_S < age_s <= PAYLOAD_STALE_S + 2 * PERIOD_S, age_s
    follow = ticks(stale_payload.records, State.FOLLOW_TRAJ)
    last_s = follow[-1].plan_time_s  # the estimate's last message came 1 s into the plan
    assert 1.0 + PAYLOAD_STALE_S - PERIOD_S <= last_s <= 1.0 + PAYLOAD_STALE_S + PERIOD_S


@pytest.fixture(scope="module")
def gamepad_lost():
    lost = ExternalEvent(State.HOVER, 1.0, Event.GAMEPAD_LOST, "gamepad")
    return fly(externals=[lost])


def test_a_lost_gamepad_in_the_air_is_safety(gamepad_lost):
    _lands_in_safety(gamepad_lost, [State.TAKE_OFF, State.HOVER])
    assert gamepad_lost.result.safety_reasons == ("GAMEPAD_LOST from gamepad",)
    hover = first_event(gamepad_lost.records, "TAKE_OFF → HOVER", EventKind.TRANSITION)
    alarm = first_event(gamepad_lost.records, "GAMEPAD_LOST from gamepad", EventKind.ALARM)
    assert alarm.t_mono_s - hover.t_mono_s == pytest.approx(1.0, abs=PERIOD_S)
    follow = first_event(gamepad_lost.records, "FOLLOW from script", EventKind.COMMAND)
    assert not follow.ok and "refuse" in follow.text  # the script's FOLLOW comes too late


@pytest.fixture(scope="module")
def low_battery():
    return fly(faults=["battery-low:vehicle=1,value=0.1,at=HOVER+1"])


def test_a_critical_battery_is_safety_before_the_scripts_follow(low_battery):
    _lands_in_safety(low_battery, [State.TAKE_OFF, State.HOVER])
    assert "battery" in low_battery.result.safety_reasons[0]
    assert "vehicle1" in low_battery.result.safety_reasons[0]
    first_event(low_battery.records, "BATTERY_CRITICAL from monitor", EventKind.ALARM)
    safety = ticks(low_battery.records, State.SAFETY)[0].snapshot.vehicles
    assert safety[0].battery_remaining_frac == pytest.approx(0.1, abs=0.01)
    assert all(v.battery_remaining_frac > 0.9 for v in safety[1:])
    assert low_battery.truth["vehicles"][0]["soc"] < 0.1  # it went on draining


@pytest.fixture(scope="module")
def failing_tick():
    def broken(self, cmd):  # the hover's setpoint computation fails, every tick
        raise FloatingPointError("controller blew up")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(SetpointShaper, "controlled", broken)
        return fly("TAKE_OFF\nwait HOVER\nsleep 30\n")


def test_a_failing_control_tick_is_safety_and_the_descent_keeps_streaming(failing_tick):
    _lands_in_safety(failing_tick, [State.TAKE_OFF, State.HOVER])
    (reason,) = failing_tick.result.safety_reasons
    assert "control tick failed" in reason and "controller blew up" in reason, reason
    said = events(failing_tick.records, EventKind.INFO, "control tick failed (1 so far)")
    assert len(said) == 1 and not said[0].ok
    safety = ticks(failing_tick.records, State.SAFETY)
    assert all(r.setpoints is not None for r in safety[:-1])  # the descent kept streaming
