"""Pure functions from the folded view to Rich renderables, one per panel of the screen."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
from rich.text import Text

from groundstation.fleet.config import FleetConfig
from groundstation.mission.machine import (
    COMMANDS,
    KILL_CONFIRM_WINDOW_S,
    Event,
    Machine,
    State,
    Verdict,
    step,
)
from groundstation.mission.preflight import check_plan, check_snapshot
from groundstation.operator.commands import Command, mission_event
from groundstation.operator.gamepad import GamepadStatus
from groundstation.planning.planfile import Plan
from groundstation.tui.keys import key_for
from groundstation.tui.plans import PlanChoice
from groundstation.tui.sparkline import sparkline
from groundstation.tui.view import FlightView

STATE_STYLE = {
    State.GROUND: "bold white on dark_green",
    State.TAKE_OFF: "bold black on yellow",
    State.HOVER: "bold white on blue",
    State.FOLLOW_TRAJ: "bold white on magenta",
    State.LANDING: "bold black on yellow",
    State.SAFETY: "bold white on red",
}
_LOG_STYLE = {
    "alarm": "bold red",
    "transition": "bold cyan",
    "command": "white",
    "preflight": "green",
    "action": "yellow",
    "gamepad": "magenta",
}


def _f(value: float, fmt: str = ".2f", nan: str = "—") -> str:
    return format(value, fmt) if math.isfinite(value) else nan


def banner(view: FlightView) -> tuple[str, str]:
    """The full-width banner: ("alarm", text) in SAFETY or after an alarm, ("warn", text)
    while a kill awaits confirmation, ("", "") when calm. A dead flight side outranks all."""
    if view.side_down:
        return "alarm", f"FLIGHT SIDE DOWN — no setpoints: PX4 failsafes only\n{view.side_down}"
    if view.state is State.SAFETY:
        why = "; ".join(view.safety_reasons[-2:]) or "SAFETY"
        return "alarm", f"SAFETY — holding, then descending and disarming\n{why}"
    if view.alarm_showing:
        return "alarm", f"ALARM\n{view.alarm_text}"
    kill_s = view.kill_requested_s
    if kill_s is not None and view.now_s - kill_s <= KILL_CONFIRM_WINDOW_S:
        return "warn", "KILL requested: confirm to force-disarm all four"
    return "", ""


def _cell(value: float, width: int, fmt: str = ".2f") -> str:
    return _f(value, fmt).rjust(width)


def fleet_table(view: FlightView) -> Text:
    """Per vehicle: link age, armed, mode, battery V, A, W and %, position NED.

    Fixed-width text rather than a Rich table: it is redrawn every frame."""
    out = Text()
    out.append(
        "veh sys  link s  armed     mode          V      A      W    %"
        "      N m     E m     D m  status",
        "bold",
    )
    tick = view.last_tick
    if tick is None:
        out.append("\nno telemetry yet", "dim")
        return out
    for v in tick.snapshot.vehicles:
        out.append(f"\n{v.cable:>3} {v.system_id:>3} ")
        out.append(_cell(v.heard_age_s, 7), "green" if v.link_alive else "bold white on red")
        out.append("  ")
        out.append(f"{'ARMED' if v.armed else 'disarmed':<9}", "bold yellow" if v.armed else "dim")
        pct = v.battery_remaining_frac * 100
        out.append(
            f" {v.flight_mode[:12]:<12}{_cell(v.battery_voltage_v, 6)}"
            f"{_cell(v.battery_current_a, 7, '.1f')}"
            f"{_cell(v.battery_voltage_v * v.battery_current_a, 7, '.0f')}"
        )
        out.append(_cell(pct, 5, ".0f"), "bold red" if pct < 30 else "")
        n, e, d = v.pos_ned_m
        out.append(f"{_cell(n, 9)}{_cell(e, 8)}{_cell(d, 8)}  {v.status_text}")
    return out


def payload_panel(view: FlightView) -> Text:
    """The payload's measured state against the plan's reference, and the tracking error."""
    out = Text()
    out.append("          measured  reference     error", "bold")
    tick = view.last_tick
    if tick is None:
        return out
    x = tick.snapshot.payload.state
    cmd = tick.command
    ref = cmd.x_ref if cmd is not None else np.full(12, math.nan)
    deg = 180 / math.pi
    rows = (
        ("N m", 0, 1.0),
        ("E m", 1, 1.0),
        ("D m", 2, 1.0),
        ("φ °", 3, deg),
        ("θ °", 4, deg),
        ("ψ °", 5, deg),
        ("vN m/s", 6, 1.0),
        ("vE m/s", 7, 1.0),
        ("vD m/s", 8, 1.0),
    )
    for label, i, scale in rows:
        out.append(
            f"\n{label:<8}{_cell(x[i] * scale, 10)}{_cell(ref[i] * scale, 11)}"
            f"{_cell((x[i] - ref[i]) * scale, 10)}"
        )
    err = cmd.position_error_m if cmd is not None else math.nan
    out.append(f"\n{'|Δp| m':<8}{'':>21}{_cell(err, 10, '.3f')}", "bold")
    plan_t = tick.plan_time_s if tick.plan_time_s is not None else math.nan
    out.append(
        f"\n{'age s':<8}{_cell(tick.snapshot.payload.age_s, 10)}"
        f"   plan t {_cell(plan_t, 5, '.1f')} s"
    )
    return out


def allowed_now(state: State) -> list[Event]:
    """The operator commands that would change something in `state` (KILL always can)."""
    machine = Machine(state)
    return [
        e for e in COMMANDS if e is Event.KILL or step(machine, e, 0.0)[1].verdict is Verdict.MOVE
    ]


def mission_panel(view: FlightView, gamepad: GamepadStatus) -> Text:
    """The state, the commands allowed now with their keys, the gamepad and its last input."""
    out = Text()
    out.append(f" {view.state.value} ", STATE_STYLE[view.state])
    nxt = mission_event(Command.NEXT, view.state)
    out.append(f"   next (n / pad A): {nxt.label if nxt else '—'}\n")
    out.append("allowed now: ", "bold")
    for e in allowed_now(view.state):
        out.append(
            f"[{key_for(Command[e.label])}] {e.label}  ",
            "bold red" if e is Event.SAFETY or e is Event.KILL else "",
        )
    out.append("\n")
    if view.last_command is not None:
        out.append("last command: ", "bold")
        out.append(f"{view.last_command.text}\n", "" if view.last_command.ok else "bold red")
    if gamepad.fault:
        out.append(f"gamepad: {gamepad.fault}", "bold white on red")
    elif gamepad.connected:
        out.append(f"gamepad: {gamepad.name} connected", "green")
    else:
        out.append("gamepad: none connected", "bold yellow")
    if gamepad.last_command is not None:
        ago = view.now_s - (gamepad.last_command_s or math.nan)
        out.append(f" · last {gamepad.last_command.value} ({_f(ago, '.1f', '?')} s ago)")
    return out


def plan_panel(
    plans: tuple[PlanChoice, ...], selected: int, loaded: PlanChoice | None, state: State
) -> Text:
    """The plans in missions/plans with their summaries; the loaded one is marked."""
    out = Text()
    for i, choice in enumerate(plans):
        mark = "▶" if i == selected else " "
        style = "bold reverse" if i == selected else ""
        out.append(f"{mark} {choice.mission:<12} {choice.describe()}", style)
        if loaded is not None and choice.path == loaded.path:
            out.append(" ●", "bold green")
        out.append("\n")
    hint = "● loaded · " + ("↑/↓ or D-pad to pick" if state is State.GROUND else "fixed in flight")
    out.append(hint, "dim")
    return out


def plots(view: FlightView, width: int) -> Text:
    """Sparklines of each cable's commanded tension and each vehicle's power, with spreads."""
    out = Text()
    for title, series, unit in (("T", view.tension_n, "N"), ("P", view.power_w, "W")):
        finite = [v for s in series for v in s if math.isfinite(v)]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        for i, s in enumerate(series):
            last = s[-1] if s else math.nan
            out.append(f"{title}{i + 1} ", "bold")
            out.append(sparkline(list(s), width, lo, hi), "cyan")
            out.append(f" {_f(last, '6.2f' if unit == 'N' else '6.0f')} {unit}\n")
        spread = view.spread(series)
        finite_spread = [v for v in spread if math.isfinite(v)]
        top = max(finite_spread) if finite_spread else 1.0
        out.append(f"Δ{title} ", "bold")
        out.append(sparkline(list(spread), width, 0.0, top or 1.0), "yellow")
        last = spread[-1] if spread else math.nan
        out.append(f" {_f(last, '6.2f' if unit == 'N' else '6.0f')} {unit} spread\n")
    out.append(f"scale: T/P per group over the last {len(view.power_w[0])} ticks", "dim")
    return out


def checklist(view: FlightView, config: FleetConfig | None, plan: Plan | None) -> Text:
    """The last preflight's checks; before one ran, the live checks it would start with."""
    out = Text()
    if view.preflight:
        out.append("preflight (at the last TAKE_OFF)\n", "bold")
        checks = list(view.preflight.values())
    elif config is not None and view.last_tick is not None:
        out.append("live (parameters are read at TAKE_OFF)\n", "bold")
        checks = [check_plan(plan, config)] if plan is not None else []
        checks += check_snapshot(view.last_tick.snapshot, config)
    else:
        return Text("no telemetry yet", "dim")
    for c in checks:
        out.append("✔ " if c.ok else "✘ ", "bold green" if c.ok else "bold red")
        out.append(f"{c.name}: ", "bold")
        out.append(f"{c.reason}\n", "" if c.ok else "red")
    return out


def event_log(view: FlightView, lines: int) -> Text:
    """The newest `lines` log lines, newest last, with UTC times (one row each)."""
    out = Text()
    for line in list(view.log)[-lines:]:
        stamp = datetime.fromtimestamp(line.t_utc_ns / 1e9, UTC).strftime("%H:%M:%S.%f")[:-4]
        style = "bold red" if not line.ok else _LOG_STYLE.get(line.kind, "dim")
        out.append(f"{stamp} {line.kind:<10} ", "dim")
        out.append(f"{line.text}\n", style)
    return out
