"""Fixed, recorded runner output for the TUI's deterministic tests: the records a runner
publishes on the ground, while following the plan and in SAFETY, with fixed times and values,
and a link that feeds them to the app and keeps the commands it is sent."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import fields
from pathlib import Path

import numpy as np

from groundstation.control.command import Command
from groundstation.fleet.config import load_fleet
from groundstation.fleet.snapshot import FleetSnapshot, PayloadEstimate, VehicleTelemetry
from groundstation.fly.plans import list_plans
from groundstation.fly.wire import LogLine
from groundstation.mission.machine import Action, Event, Outcome, State, Verdict
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.operator.commands import Command as OperatorCommand
from groundstation.operator.gamepad import GamepadStatus
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]
T0_MONO_S = 1000.0
T0_UTC_NS = 1_750_000_000_000_000_000
RATE_HZ = 50.0
CORNERS_NE_M = ((1.15, -0.82), (1.15, 0.82), (-1.15, 0.82), (-1.15, -0.82))


def _utc(t_mono_s: float) -> int:
    return T0_UTC_NS + round((t_mono_s - T0_MONO_S) * 1e9)


def snapshot(t: float, airborne: bool, dead: tuple[int, ...] = ()) -> FleetSnapshot:
    """Four vehicles at their corners (2.4 m up when airborne), the payload between them."""
    vehicles = []
    for i, (n, e) in enumerate(CORNERS_NE_M):
        wobble = 0.05 * math.sin(2.0 * t + i)
        current = 18.0 + 3.0 * i + 2.0 * wobble if airborne else 0.6
        age = 0.9 if i + 1 in dead else 0.02
        vehicles.append(
            VehicleTelemetry(
                cable=i + 1,
                system_id=i + 1,
                link_alive=age <= 0.5,
                heard_age_s=age,
                armed=airborne,
                flight_mode="OFFBOARD" if airborne else "HOLD",
                in_air=airborne,
                armable=True,
                pos_ned_m=(n + wobble, e, -2.4 if airborne else 0.0),
                vel_ned_mps=(0.1, 0.0, 0.0),
                position_age_s=0.02,
                battery_voltage_v=12.1 - 0.01 * i if airborne else 12.58,
                battery_current_a=current,
                battery_remaining_frac=0.93 - 0.01 * i,
                status_text="Takeoff detected" if airborne else "",
            )
        )
    state = np.zeros(12)
    state[0:3] = (0.6, 0.7, -0.66 if airborne else 0.0)
    state[6] = 0.3 if airborne else 0.0
    return FleetSnapshot(t, _utc(t), tuple(vehicles), PayloadEstimate(state, 0.02))


def command(t_plan: float) -> Command:
    """A controller command with tensions near hover, tracking a little behind the plan."""
    tensions = 2.5 + 0.08 * np.sin(t_plan * 1.5 + np.arange(4))
    u = np.empty(8)
    u[0::2], u[1::2] = tensions, np.deg2rad([45.0, 135.0, 225.0, 315.0])
    x, x_ref = np.zeros(12), np.zeros(12)
    x[0:3], x_ref[0:3] = (0.6, 0.7, -0.66), (0.62, 0.74, -0.66)
    x[6], x_ref[6] = 0.3, 0.32
    values = {
        "t_plan_s": t_plan,
        "u": u,
        "u_ref": u,
        "x": x,
        "x_ref": x_ref,
        "dx": x - x_ref,
        "saturated": np.zeros(8, bool),
    }
    for f in fields(Command):  # every other field: zero rates of the state or of the input
        values.setdefault(f.name, np.zeros(12 if f.name.startswith("x") else 8))
    return Command(**values)


def _event(t, kind, state, text, ok=True, source="runner", outcome=None) -> MissionEvent:
    return MissionEvent(t, _utc(t), kind, state, text, ok, source, outcome)


def _move(t, event, before, after, action, source, kind, reason=""):
    out = Outcome(event, Verdict.MOVE, before, after, action)
    text = f"{event.label} from {source}: move → {after.value}" + (f": {reason}" if reason else "")
    return [
        _event(t, kind, before, text, True, source, out),
        _event(t, EventKind.TRANSITION, after, f"{before.value} → {after.value}", outcome=out),
    ]


PREFLIGHT = (
    ("plan model", "plan 'hardware' made for the configured model"),
    ("parameters", "88 parameters as in the files"),
    ("links", "all vehicles heard"),
    ("disarmed", "all disarmed"),
    ("health", "all armable"),
    ("batteries", "all above 50 %"),
    ("payload estimate", "payload estimate 0.01 s old (limit 0.3 s)"),
)


def recorded(phase: State) -> list:
    """The feed at the end of a flight's GROUND, FOLLOW_TRAJ or SAFETY phase."""
    t = T0_MONO_S
    feed: list = [
        LogLine(_utc(t), "mavsdk", "info: MAVSDK version: v4.1.0"),
        _event(t, EventKind.INFO, State.GROUND, "controller ldp ready, 50 Hz"),
    ]
    if phase is State.GROUND:
        feed += [
            TickRecord(
                k,
                t + k / RATE_HZ,
                0.0,
                State.GROUND,
                snapshot(t + k / RATE_HZ, False),
                None,
                None,
                None,
            )
            for k in range(100)
        ]
        return feed
    t += 2.0
    feed += [_event(t, EventKind.PREFLIGHT, State.GROUND, f"{n}: {r}") for n, r in PREFLIGHT]
    feed += _move(
        t,
        Event.TAKE_OFF,
        State.GROUND,
        State.TAKE_OFF,
        Action.ARM_AND_CLIMB,
        "keyboard",
        EventKind.COMMAND,
    )
    feed += [_event(t + 1.2, EventKind.ACTION, State.TAKE_OFF, "arm: all four ok")]
    t += 13.0
    feed += _move(
        t, Event.LIFTED, State.TAKE_OFF, State.HOVER, Action.HOLD_HERE, "runner", EventKind.INFO
    )
    t += 2.0
    feed += _move(
        t,
        Event.FOLLOW,
        State.HOVER,
        State.FOLLOW_TRAJ,
        Action.START_TRAJECTORY,
        "gamepad",
        EventKind.COMMAND,
    )
    for k in range(250):
        tk = t + k / RATE_HZ
        feed.append(
            TickRecord(
                k, tk, 0.0, State.FOLLOW_TRAJ, snapshot(tk, True), None, command(tk - t), tk - t
            )
        )
    if phase is State.FOLLOW_TRAJ:
        return feed
    t += 5.0
    feed += _move(
        t,
        Event.LINK_LOST,
        State.FOLLOW_TRAJ,
        State.SAFETY,
        Action.SAFETY_HOLD_THEN_DESCEND,
        "monitor",
        EventKind.ALARM,
        "vehicle2 (system 2) silent for 0.52 s > 0.5 s",
    )
    feed += [
        _event(
            t, EventKind.INFO, State.SAFETY, "SAFETY: holding here for 0.48 s, then down at 0.5 m/s"
        )
    ]
    feed += [
        TickRecord(
            k,
            t + k / RATE_HZ,
            0.0,
            State.SAFETY,
            snapshot(t + k / RATE_HZ, True, dead=(2,)),
            None,
            None,
            None,
        )
        for k in range(25)
    ]
    return feed


def flight() -> list[tuple[State, list]]:
    """One recorded flight as it arrives, phase by phase: (the state it is in after, the
    records that bring it there) for GROUND, FOLLOW_TRAJ and SAFETY."""
    ground, follow, safety = (recorded(p) for p in (State.GROUND, State.FOLLOW_TRAJ, State.SAFETY))
    common = 2  # the MAVSDK and controller lines every phase starts with
    return [
        (State.GROUND, ground),
        (State.FOLLOW_TRAJ, follow[common:]),
        (State.SAFETY, safety[len(follow) :]),
    ]


class RecordedLink:
    """The app's link over recorded records: commands and notes are kept, not flown."""

    def __init__(self, phase: State, gamepad: GamepadStatus | None = None) -> None:
        self.feed = deque(recorded(phase))
        self.plans = list_plans(ROOT / "missions" / "plans")
        # the recorded flight is the hardware plan's
        self.selected = next(i for i, c in enumerate(self.plans) if c.mission == "hardware")
        self.loaded = self.plans[self.selected]
        self.fleet_config = load_fleet(ROOT / "missions" / "fleet.toml")
        self.loaded_plan = load_plan(self.loaded.path)
        self.state = phase
        self.sent: list[tuple[OperatorCommand, str]] = []
        self._gamepad = gamepad or GamepadStatus(False)

    def gamepad_status(self) -> GamepadStatus:
        return self._gamepad

    def command(self, command: OperatorCommand, source: str) -> None:
        self.sent.append((command, source))

    def note(self, kind: str, text: str, ok: bool = True) -> None:
        self.feed.append(LogLine(T0_UTC_NS, kind, text, ok))
