"""Pure functions from the folded view to Rich renderables, one per panel of the screen, each
fitted to the panel's content width (and rows, where it has more to show than may fit)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np
from rich.cells import cell_len
from rich.text import Text

from groundstation.fleet.config import FleetConfig, all_of
from groundstation.fleet.snapshot import VehicleTelemetry
from groundstation.fly.plans import PlanChoice
from groundstation.mission.machine import (
    COMMANDS,
    KILL_CONFIRM_WINDOW_S,
    Event,
    Machine,
    State,
    Verdict,
    step,
)
from groundstation.mission.preflight import Check, check_plan, check_snapshot
from groundstation.operator.commands import Command, mission_event
from groundstation.operator.gamepad import GamepadStatus
from groundstation.planning.planfile import Plan
from groundstation.tui.keys import key_for
from groundstation.tui.sparkline import sparkline
from groundstation.tui.table import (
    Column,
    append_row,
    fit,
    fit_columns,
    header,
    number,
    table_width,
)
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
        return "warn", f"KILL requested: confirm to force-disarm {all_of(view.n_vehicles)}"
    return "", ""


def banner_lines(text: str, width: int) -> list[str]:
    """The banner's text word-wrapped to `width`, so its rows are known before it is drawn."""
    if not text:
        return []
    width = max(1, width)
    return [row for para in text.split("\n") for row in textwrap.wrap(para, width) or [""]]


# ---------------------------------------------------------------------------------- fleet


def _vehicle_columns() -> tuple[tuple[Column, ...], tuple[Column, ...]]:
    """(required, optional) columns of the fleet table; the optional ones in the order they
    are kept as the width grows."""

    def link(v: VehicleTelemetry) -> tuple[str, str]:
        return number(v.heard_age_s, 7), "green" if v.link_alive else "bold white on red"

    def armed(v: VehicleTelemetry) -> tuple[str, str]:
        return f"{'ARMED' if v.armed else 'disarmed':<8}", "bold yellow" if v.armed else "dim"

    def pct(v: VehicleTelemetry) -> tuple[str, str]:
        frac = v.battery_remaining_frac * 100
        return number(frac, 4, ".0f"), "bold red" if frac < 30 else ""

    def current(v: VehicleTelemetry) -> tuple[str, str]:
        if not v.current_measured and math.isfinite(v.battery_current_a):
            return f"{'none':>6}", "dim"  # PX4's −1 A: no current sensor
        return number(v.battery_current_a, 6, ".1f"), ""

    def power(v: VehicleTelemetry) -> tuple[str, str]:
        return number(v.battery_power_w, 6, ".0f"), ""

    def pos(v: VehicleTelemetry) -> tuple[str, str]:
        return " ".join(number(x, 6) for x in v.pos_ned_m), ""

    required = (
        Column("veh", 3, lambda v: (f"{v.cable:>3}", "")),
        Column("link s", 7, link),
        Column("armed", 8, armed, align_left=True),
        Column("mode", 12, lambda v: (f"{v.flight_mode[:12]:<12}", ""), align_left=True),
        Column("V", 6, lambda v: (number(v.battery_voltage_v, 6), "")),
        Column("%", 4, pct),
    )
    optional = (
        Column("A", 6, current),
        Column("W", 6, power),
        Column("   N m    E m    D m", 20, pos),
        Column("sys", 3, lambda v: (f"{v.system_id:>3}", "")),
    )
    return required, optional


VEHICLE_COLUMNS = _vehicle_columns()
STATUS_MIN_COLS = 16  # "Takeoff detected": the status text is the last column, cut with …


def fleet_table(view: FlightView, width: int) -> Text:
    """One row per vehicle: link age, armed, mode, battery V and %, then as many of A, W,
    position NED and system id as fit in `width`, and the status text in what is left."""
    columns = fit_columns(*VEHICLE_COLUMNS, width, STATUS_MIN_COLS)
    rest = width - table_width(columns) - 1
    out = Text(f"{header(columns)} {fit('status', rest)}", "bold")
    tick = view.last_tick
    if tick is None:
        out.append("\nno telemetry yet", "dim")
        return out
    for v in tick.snapshot.vehicles:
        out.append("\n")
        append_row(out, columns, v)
        out.append(f" {fit(v.status_text, rest)}")
    return out


# -------------------------------------------------------------------------------- payload

_DEG = 180 / math.pi
ERROR_ROW = "|Δp| m"
AGE_ROW = "age"
# (label, index into the state, scale) in display order, after the |Δp| row.
_PAYLOAD_ROWS = (
    ("N m", 0, 1.0),
    ("E m", 1, 1.0),
    ("D m", 2, 1.0),
    ("φ °", 3, _DEG),
    ("θ °", 4, _DEG),
    ("ψ °", 5, _DEG),
    ("vN m/s", 6, 1.0),
    ("vE m/s", 7, 1.0),
    ("vD m/s", 8, 1.0),
)
# The rows a short panel keeps, most wanted first: the tracking error, the position, the
# estimate's age, the velocity, the attitude.
PAYLOAD_KEEP = (
    ERROR_ROW,
    "N m",
    "E m",
    "D m",
    AGE_ROW,
    "vN m/s",
    "vE m/s",
    "vD m/s",
    "φ °",
    "θ °",
    "ψ °",
)
PAYLOAD_LINES = 1 + len(PAYLOAD_KEEP)  # the header, then every row


def _payload_columns() -> tuple[tuple[Column, ...], tuple[Column, ...]]:
    """(required, optional) columns of the payload table: the error first."""

    def value(key: str, width: int) -> Callable[[dict], tuple[str, str]]:
        def cell(row: dict) -> tuple[str, str]:
            if key not in row:
                return " " * width, ""
            return number(row[key], width, row.get("fmt", ".2f")), row.get("style", "")

        return cell

    required = (
        Column("", 7, lambda row: (f"{row['label']:<7}", row.get("style", "")), True),
        Column("error", 8, value("error", 8)),
    )
    optional = (
        Column("measured", 8, value("measured", 8)),
        Column("reference", 9, value("reference", 9)),
    )
    return required, optional


PAYLOAD_COLUMNS = _payload_columns()
PAYLOAD_MIN_COLS = table_width(PAYLOAD_COLUMNS[0])
PAYLOAD_ALL_COLS = table_width(PAYLOAD_COLUMNS[0] + PAYLOAD_COLUMNS[1])


def payload_panel(view: FlightView, width: int, lines: int) -> Text:
    """The payload's tracking error, and as many of the measured and reference columns as fit
    in `width`; as many rows as fit in `lines`, kept in PAYLOAD_KEEP's order."""
    columns = fit_columns(*PAYLOAD_COLUMNS, width)
    out = Text(header(columns), "bold")
    tick = view.last_tick
    if tick is None:
        return out
    keep = set(PAYLOAD_KEEP[: max(0, lines - 1)])
    x = tick.snapshot.payload.state
    cmd = tick.command
    ref = cmd.x_ref if cmd is not None else np.full(12, math.nan)
    rows = []
    if ERROR_ROW in keep:
        err = cmd.position_error_m if cmd is not None else math.nan
        rows.append({"label": ERROR_ROW, "error": err, "fmt": ".3f", "style": "bold"})
    rows += [
        {
            "label": label,
            "error": (x[i] - ref[i]) * scale,
            "measured": x[i] * scale,
            "reference": ref[i] * scale,
        }
        for label, i, scale in _PAYLOAD_ROWS
        if label in keep
    ]
    for row in rows:
        out.append("\n")
        append_row(out, columns, row)
    if AGE_ROW in keep:
        out.append("\n" + fit(f"estimate {_f(tick.snapshot.payload.age_s)} s old", width), "dim")
    return out


# -------------------------------------------------------------------------------- mission

MISSION_LINES = 6  # state, allowed, last command (up to two lines), plan, gamepad
MISSION_MIN_COLS = 55  # "allowed now: " and HOVER's four commands on one line
LAST_COMMAND_LINES = 2


def allowed_now(state: State) -> list[Event]:
    """The operator commands that would change something in `state` (KILL always can)."""
    machine = Machine(state)
    return [
        e for e in COMMANDS if e is Event.KILL or step(machine, e, 0.0)[1].verdict is Verdict.MOVE
    ]


def mission_panel(
    view: FlightView, gamepad: GamepadStatus, plan: PlanChoice | None, width: int
) -> Text:
    """The state, the commands allowed now with their keys, the last command's outcome, the
    loaded plan, the gamepad and its last input; each line fitted to `width` (the last
    command wraps onto a second line, then is cut)."""
    width = max(1, width)
    lines: list[Text] = []
    line = Text()
    line.append(f" {view.state.value} ", STATE_STYLE[view.state])
    nxt = mission_event(Command.NEXT, view.state)
    line.append(f"   next (n / pad A): {nxt.label if nxt else '—'}")
    lines.append(line)
    line = Text("allowed now: ", "bold")
    for i, e in enumerate(allowed_now(view.state)):
        line.append("  " if i else "")
        line.append(
            f"[{key_for(Command[e.label])}] {e.label}",
            "bold red" if e is Event.SAFETY or e is Event.KILL else "",
        )
    lines.append(line)
    if view.last_command is not None:
        text = f"last command: {view.last_command.text}"
        style = "" if view.last_command.ok else "bold red"
        wrapped = textwrap.wrap(text, max(width, 8), max_lines=LAST_COMMAND_LINES, placeholder=" …")
        for k, row in enumerate(wrapped):
            line = Text(row, style)
            if k == 0:
                line.stylize("bold", 0, len("last command:"))
            lines.append(line)
    if plan is not None:
        line = Text(f"plan: {plan.mission} ({_f(plan.duration_s, '.1f', '?')} s)")
        tick = view.last_tick
        if tick is not None and tick.plan_time_s is not None:
            line.append(f" · plan t {tick.plan_time_s:.1f} s")
        lines.append(line)
    lines.append(_gamepad_line(view, gamepad, width))
    for line in lines:
        line.truncate(width, overflow="ellipsis")
    return Text("\n").join(lines)


def _gamepad_line(view: FlightView, gamepad: GamepadStatus, width: int) -> Text:
    """The pad's state and, kept whole, its last input; the name is what gets cut."""
    if gamepad.fault:
        head, style = f"gamepad: {gamepad.fault}", "bold white on red"
    elif gamepad.connected:
        head, style = f"gamepad: {gamepad.name} connected", "green"
    else:
        head, style = "gamepad: none connected", "bold yellow"
    tail = ""
    if gamepad.last_command is not None:
        ago = view.now_s - (gamepad.last_command_s or math.nan)
        tail = f" · last {gamepad.last_command.value} ({_f(ago, '.1f', '?')} s ago)"
    line = Text(fit(head, max(width - cell_len(tail), len("gamepad: ") + 2)), style)
    line.append(tail)
    return line


# ------------------------------------------------------------------------------- details


def plan_panel(
    plans: tuple[PlanChoice, ...],
    selected: int,
    loaded: PlanChoice | None,
    state: State,
    lines: int,
) -> Text:
    """The plans with their summaries, the loaded one marked; if not all fit in `lines`, the
    ones around the selected one."""
    shown = max(1, lines - 1)  # the last line is the hint
    first = min(max(0, selected - shown // 2), max(0, len(plans) - shown))
    out = Text()
    for i in range(first, min(len(plans), first + shown)):
        choice = plans[i]
        mark = "▶" if i == selected else " "
        style = "bold reverse" if i == selected else ""
        out.append(f"{mark} {choice.mission:<12} {choice.describe()}", style)
        if loaded is not None and choice.path == loaded.path:
            out.append(" ●", "bold green")
        out.append("\n")
    hint = "● loaded · " + ("↑/↓ or D-pad to pick" if state is State.GROUND else "fixed in flight")
    out.append(hint, "dim")
    return out


PLOT_LINES = 11  # T1…T4, ΔT, P1…P4, ΔP, the scale: one column
PLOT_PAIRED_LINES = 6  # the same with tension and power side by side
_PLOT_LABEL_COLS, _PLOT_VALUE_COLS = 3, 9  # "T1 " and " 123.45 N"
PLOT_PAIRED_MIN_COLS = 2 * (_PLOT_LABEL_COLS + 8 + _PLOT_VALUE_COLS) + 2


def plot_lines_wanted(width: int) -> int:
    """The lines `plots` draws in `width` when given the fewest it needs."""
    return PLOT_PAIRED_LINES if width >= PLOT_PAIRED_MIN_COLS else PLOT_LINES


def plots(view: FlightView, width: int, lines: int = PLOT_LINES) -> Text:
    """Sparklines of each cable's commanded tension and each vehicle's power, with their
    spreads (max − min across the vehicles): one above the other in `lines` ≥ PLOT_LINES,
    else side by side (where `width` allows), the spreads on top."""
    paired = lines < PLOT_LINES and width >= PLOT_PAIRED_MIN_COLS
    col = (width - 2) // 2 if paired else width
    groups = [
        _plot_group(view, "T", view.tension_n, "N", col),
        _plot_group(view, "P", view.power_w, "W", col),
    ]
    out = Text()
    if paired:  # the spreads first: a short panel keeps them
        rows = list(zip(*groups, strict=True))
        for left, right in rows[-1:] + rows[:-1]:
            left.pad_right(col - left.cell_len)
            out.append_text(left)
            out.append("  ")
            out.append_text(right)
            out.append("\n")
    else:
        for line in groups[0] + groups[1]:
            out.append_text(line)
            out.append("\n")
    scale = f"Δ: spread · scale per group, last {len(view.power_w[0])} ticks"
    out.append(fit(scale, width), "dim")
    return out


def _plot_group(view: FlightView, title: str, series, unit: str, width: int) -> list[Text]:
    spark_cols = max(1, width - _PLOT_LABEL_COLS - _PLOT_VALUE_COLS)
    fmt = "6.2f" if unit == "N" else "6.0f"
    finite = [v for s in series for v in s if math.isfinite(v)]
    lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    spread = view.spread(series)
    finite_spread = [v for v in spread if math.isfinite(v)]
    top = max(finite_spread) if finite_spread else 1.0
    rows = [(f"{title}{i + 1} ", s, lo, hi, "cyan") for i, s in enumerate(series)]
    rows.append((f"Δ{title} ", spread, 0.0, top or 1.0, "yellow"))
    out = []
    for label, values, low, high, colour in rows:
        line = Text(label, "bold")
        line.append(sparkline(list(values), spark_cols, low, high), colour)
        last = values[-1] if values else math.nan
        line.append(f" {_f(last, fmt)} {unit}")
        out.append(line)
    return out


def checklist(view: FlightView, config: FleetConfig | None, plan: Plan | None) -> tuple[str, Text]:
    """(title, lines) of the preflight: the last TAKE_OFF's checks, or before one ran the live
    checks it would start with; failures first, the counts in the title."""
    if view.preflight:
        what = "preflight (at the last TAKE_OFF)"
        checks = list(view.preflight.values())
    elif config is not None and view.last_tick is not None:
        what = "live (parameters are read at TAKE_OFF)"
        checks = [check_plan(plan, config)] if plan is not None else []
        checks += check_snapshot(view.last_tick.snapshot, config)
    else:
        return "preflight", Text("no telemetry yet", "dim")
    failed = [c for c in checks if not c.ok]
    title = f"preflight: {len(checks) - len(failed)} ✔" + (f" {len(failed)} ✘" if failed else "")
    out = Text(f"{what}\n", "bold")
    for c in failed + [c for c in checks if c.ok]:
        _check_line(out, c)
    out.rstrip()
    return title, out


def _check_line(out: Text, check: Check) -> None:
    out.append("✔ " if check.ok else "✘ ", "bold green" if check.ok else "bold red")
    out.append(f"{check.name}: ", "bold")
    out.append(f"{check.reason}\n", "" if check.ok else "red")


LOG_MIN_LINES = 4


def event_log(view: FlightView, lines: int) -> Text:
    """The newest `lines` log lines, newest last, with UTC times (one row each)."""
    out = Text()
    for line in list(view.log)[-lines:]:
        stamp = datetime.fromtimestamp(line.t_utc_ns / 1e9, UTC).strftime("%H:%M:%S.%f")[:-4]
        style = "bold red" if not line.ok else _LOG_STYLE.get(line.kind, "dim")
        out.append(f"{stamp} {line.kind:<10} ", "dim")
        out.append(f"{line.text}\n", style)
    return out
