"""The mission state machine: every (state, event) pair, guards and the kill confirmation."""

from __future__ import annotations

import pytest

from groundstation.mission.flight import SECOND_SIGNAL_GRACE_S as GRACE
from groundstation.mission.flight import SignalRule
from groundstation.mission.machine import (
    ALARMS,
    KILL_CONFIRM_WINDOW_S,
    TABLE,
    WARNINGS,
    Action,
    Conditions,
    Event,
    Machine,
    State,
    Verdict,
    step,
)

G, T, H, F, L, S = "GROUND", "TAKE_OFF", "HOVER", "FOLLOW_TRAJ", "LANDING", "SAFETY"

# Written out by hand from the issue and the paper, independently of the table: the target
# state of every move, "stay" or "refuse". Alarms are checked separately below; a failed
# flight recorder is told to the operator and changes nothing (the flight goes on unrecorded).
EXPECTED = {
    G: {
        "TAKE_OFF": T,
        "FOLLOW": "refuse",
        "HOLD": "refuse",
        "GOTO": "refuse",
        "LAND": "stay",
        "SAFETY": "stay",
        "LIFTED": "stay",
        "TRAJECTORY_DONE": "stay",
        "LANDED": "stay",
        "ARM_FAILED": "stay",
        "RECORDER_FAILED": "stay",
    },
    T: {
        "TAKE_OFF": "stay",
        "FOLLOW": "refuse",
        "HOLD": H,
        "GOTO": "refuse",
        "LAND": L,
        "SAFETY": S,
        "LIFTED": H,
        "TRAJECTORY_DONE": "stay",
        "LANDED": G,
        "ARM_FAILED": G,
        "RECORDER_FAILED": "stay",
    },
    H: {
        "TAKE_OFF": "stay",
        "FOLLOW": F,
        "HOLD": "stay",
        "GOTO": "replan",
        "LAND": L,
        "SAFETY": S,
        "LIFTED": "stay",
        "TRAJECTORY_DONE": "stay",
        "LANDED": "stay",
        "ARM_FAILED": "stay",
        "RECORDER_FAILED": "stay",
    },
    F: {
        "TAKE_OFF": "stay",
        "FOLLOW": "stay",
        "HOLD": H,
        "GOTO": "refuse",
        "LAND": "refuse",
        "SAFETY": S,
        "LIFTED": "stay",
        "TRAJECTORY_DONE": H,
        "LANDED": "stay",
        "ARM_FAILED": "stay",
        "RECORDER_FAILED": "stay",
    },
    L: {
        "TAKE_OFF": "refuse",
        "FOLLOW": "refuse",
        "HOLD": H,
        "GOTO": "refuse",
        "LAND": "stay",
        "SAFETY": S,
        "LIFTED": "stay",
        "TRAJECTORY_DONE": "stay",
        "LANDED": G,
        "ARM_FAILED": "stay",
        "RECORDER_FAILED": "stay",
    },
    S: {
        "TAKE_OFF": "refuse",
        "FOLLOW": "refuse",
        "HOLD": "refuse",
        "GOTO": "refuse",
        "LAND": "stay",
        "SAFETY": "stay",
        "LIFTED": "stay",
        "TRAJECTORY_DONE": "stay",
        "LANDED": G,
        "ARM_FAILED": "stay",
        "RECORDER_FAILED": "stay",
    },
}


def test_table_is_total_for_every_state_and_event_but_kill():
    pairs = {(s, e) for s in State for e in Event if e is not Event.KILL}
    assert set(TABLE) == pairs


@pytest.mark.parametrize("state", list(State), ids=lambda s: s.value)
def test_walk_every_event_from_every_state(state):
    for event in Event:
        if event is Event.KILL:
            continue
        machine, out = step(Machine(state), event, 0.0)
        assert out.before is state and out.event is event
        if event in ALARMS:
            want = S if state.value in (T, H, F, L) else "stay"
        elif event in WARNINGS:  # the operator decides: nothing moves by itself
            want = "stay"
        else:
            want = EXPECTED[state.value][event.label]
        if want == "stay":
            assert (out.verdict, out.after, out.action) == (Verdict.STAY, state, Action.NONE)
            assert out.reason, f"a stay needs a reason: {state} {event}"
        elif want == "replan":  # the vehicles keep hovering while the worker plans
            assert (out.verdict, out.after, out.action) == (Verdict.STAY, state, Action.REPLAN)
        elif want == "refuse":
            assert out.verdict is Verdict.REFUSE and out.after is state
            assert out.reason and machine.state is state
        else:
            assert out.verdict is Verdict.MOVE and out.after.value == want
            assert machine.state.value == want


@pytest.mark.parametrize(
    "state", [State.TAKE_OFF, State.HOVER, State.FOLLOW_TRAJ, State.LANDING], ids=lambda s: s.value
)
def test_every_alarm_while_airborne_enters_safety_with_hold_then_descend(state):
    for alarm in ALARMS:
        _, out = step(Machine(state), alarm, 0.0)
        assert out.after is State.SAFETY
        assert out.action is Action.SAFETY_HOLD_THEN_DESCEND


def test_actions_on_entry():
    cases = {
        (State.GROUND, Event.TAKE_OFF): Action.ARM_AND_CLIMB,
        (State.TAKE_OFF, Event.LIFTED): Action.HOLD_HERE,
        (State.TAKE_OFF, Event.ARM_FAILED): Action.DISARM,
        (State.HOVER, Event.FOLLOW): Action.START_TRAJECTORY,
        (State.FOLLOW_TRAJ, Event.TRAJECTORY_DONE): Action.HOLD_HERE,
        (State.HOVER, Event.LAND): Action.DESCEND,
        (State.LANDING, Event.LANDED): Action.END,
        (State.SAFETY, Event.LANDED): Action.END,
    }
    for (state, event), action in cases.items():
        assert step(Machine(state), event, 0.0)[1].action is action


def test_take_off_refused_with_the_preflight_reason():
    cond = Conditions(preflight_ok=False, preflight_reason="vehicle3: battery 31 % < 50 %")
    machine, out = step(Machine(), Event.TAKE_OFF, 0.0, cond)
    assert out.verdict is Verdict.REFUSE and machine.state is State.GROUND
    assert "battery 31 %" in out.reason


@pytest.mark.parametrize("state", list(State), ids=lambda s: s.value)
def test_kill_needs_a_second_kill_within_the_window(state):
    m1, first = step(Machine(state), Event.KILL, 10.0)
    assert first.verdict is Verdict.STAY and m1.state is state and "again" in first.reason
    m2, second = step(m1, Event.KILL, 10.0 + KILL_CONFIRM_WINDOW_S - 0.1)
    assert second.action is Action.KILL_ALL and m2.state is State.GROUND
    assert m2.kill_requested_s is None


def test_kill_confirmation_expires():
    m1, _ = step(Machine(State.HOVER), Event.KILL, 10.0)
    m2, late = step(m1, Event.KILL, 10.0 + KILL_CONFIRM_WINDOW_S + 0.1)
    assert late.verdict is Verdict.STAY and m2.state is State.HOVER
    _, third = step(m2, Event.KILL, 10.0 + KILL_CONFIRM_WINDOW_S + 0.5)
    assert third.action is Action.KILL_ALL


def test_step_is_pure():
    m = Machine(State.HOVER)
    step(m, Event.FOLLOW, 0.0)
    step(m, Event.KILL, 0.0)
    assert m == Machine(State.HOVER)


def test_goto_and_follow_are_refused_with_the_runners_reason_in_hover():
    """HOLD → GOTO → FOLLOW is the normal path; the runner's refusals (re-planner not ready,
    a re-plan under way, the payload gone from a re-plan's start) come back as the reason."""
    hover = Machine(State.HOVER)
    for event, why in [
        (Event.GOTO, Conditions(goto_refusal="re-planner still starting")),
        (Event.FOLLOW, Conditions(follow_refusal="re-plan to C under way")),
    ]:
        machine, out = step(hover, event, 0.0, why)
        reason = why.goto_refusal or why.follow_refusal
        assert (out.verdict, out.reason, machine.state) == (Verdict.REFUSE, reason, State.HOVER)
    machine, out = step(Machine(State.FOLLOW_TRAJ), Event.HOLD, 0.0)
    machine, out = step(machine, Event.GOTO, 0.0)
    assert out.action is Action.REPLAN and machine.state is State.HOVER
    machine, out = step(machine, Event.FOLLOW, 0.0)
    assert out.action is Action.START_TRAJECTORY and machine.state is State.FOLLOW_TRAJ


def test_signal_rule_absorbs_a_panicked_second_press():
    """First signal in the air: SAFETY; a second within the grace: ignored; a third, or a
    second after the grace, stops; on the ground the first stops."""

    def verdicts(times_s, on_ground=False):
        rule = SignalRule()
        return [rule.verdict(t, on_ground) for t in times_s]

    assert verdicts([10.0, 10.3]) == ["safety", "ignore"]
    assert verdicts([10.0, 10.3, 10.6]) == ["safety", "ignore", "stop"]
    assert verdicts([10.0, 10.0 + GRACE]) == ["safety", "stop"]
    assert verdicts([10.0, 10.0 + GRACE - 1e-3, 10.0 + GRACE + 5]) == ["safety", "ignore", "stop"]
    assert verdicts([10.0, 10.3], on_ground=True) == ["stop", "stop"]
