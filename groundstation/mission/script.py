"""Scripted operator sequences: the same commands a gamepad or keyboard sends, with timing.

One step a line, `#` starts a comment:

- `COMMAND` — an operator command (TAKE_OFF, FOLLOW, HOLD, LAND, SAFETY, KILL);
- `goto WAYPOINT` — GOTO: in HOVER, re-plan from the measured state to a mission waypoint;
- `wait STATE [TIMEOUT_S]` — until the mission is in STATE (default timeout 120 s);
- `wait replan [TIMEOUT_S]` — until the re-plan asked for is ready (the script stops if it
  failed or is dropped);
- `wait replanner [TIMEOUT_S]` — until the re-planner worker has built its NLP and GOTO can
  be asked for (the script stops if the worker is unavailable); on a loaded machine the
  niced worker can take tens of seconds;
- `wait file PATH [TIMEOUT_S]` — until PATH (no spaces; relative to the working directory)
  exists (at once if it already does): a hold released from outside the flight, by a ground
  crew's tool or a test; in simulated time nothing outside can release it in time;
- `sleep SECONDS`.

Every sleep and wait counts in the flight's clock (`runner.clock`): the wall clock on
hardware, the simulator's time in simulation.

A script stops early when the flight is over (landed, refused, killed).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.mission.machine import COMMANDS, Event, State
from groundstation.mission.runner import MissionRunner
from groundstation.tomlfile import read_text

DEFAULT_WAIT_TIMEOUT_S = 120.0
MAX_SECONDS = 3600.0  # the longest sleep or wait a script may ask for
MAX_STEPS = 10_000
DEFAULT_SCRIPT = """\
# take off, hover, follow the plan, hover at its end, land
TAKE_OFF
wait HOVER
sleep 2
FOLLOW
wait FOLLOW_TRAJ
wait HOVER
sleep 1
LAND
wait GROUND
"""


class ScriptError(ValueError):
    """A script line that cannot be parsed: bad input, nothing flown."""


class ScriptTimeout(RuntimeError):
    """A `wait` whose state did not come in time: the flight's outcome, not bad input."""


@dataclass(frozen=True)
class ScriptStep:
    """`command` (an Event; GOTO with its `waypoint`); `wait` for `state`, `wait_replan`,
    `wait_replanner` or `wait_file` (for `path`) within `seconds`; or `sleep` `seconds`."""

    kind: str
    line: int
    event: Event | None = None
    state: State | None = None
    seconds: float = 0.0
    waypoint: str | None = None
    path: Path | None = None


def parse_script(text: str, source: str = "script") -> tuple[ScriptStep, ...]:
    steps = []
    names = {e.label: e for e in COMMANDS if e is not Event.GOTO}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        where = f"{source}:{lineno}"
        head = words[0]
        if len(steps) == MAX_STEPS:
            raise ScriptError(f"{where}: more than {MAX_STEPS} steps; allowed at most {MAX_STEPS}")
        try:
            if head.upper() in names and len(words) == 1:
                steps.append(ScriptStep("command", lineno, event=names[head.upper()]))
            elif head.lower() == "goto" and len(words) == 2:
                steps.append(ScriptStep("command", lineno, event=Event.GOTO, waypoint=words[1]))
            elif head == "wait" and len(words) in (2, 3) and words[1] in ("replan", "replanner"):
                timeout = _seconds(words[2], where) if len(words) == 3 else DEFAULT_WAIT_TIMEOUT_S
                steps.append(ScriptStep(f"wait_{words[1]}", lineno, seconds=timeout))
            elif head == "wait" and len(words) in (3, 4) and words[1] == "file":
                timeout = _seconds(words[3], where) if len(words) == 4 else DEFAULT_WAIT_TIMEOUT_S
                steps.append(ScriptStep("wait_file", lineno, seconds=timeout, path=Path(words[2])))
            elif head == "wait" and len(words) in (2, 3):
                timeout = _seconds(words[2], where) if len(words) == 3 else DEFAULT_WAIT_TIMEOUT_S
                steps.append(
                    ScriptStep("wait", lineno, state=State[words[1].upper()], seconds=timeout)
                )
            elif head == "sleep" and len(words) == 2:
                steps.append(ScriptStep("sleep", lineno, seconds=_seconds(words[1], where)))
            else:
                raise ValueError
        except ScriptError:
            raise
        except (KeyError, ValueError):
            raise ScriptError(
                f"{where}: {raw.strip()!r}: expected one of {sorted(names)}, 'goto WAYPOINT', "
                f"'wait STATE [TIMEOUT_S]' with STATE in {[s.value for s in State]}, "
                f"'wait replan [TIMEOUT_S]', 'wait replanner [TIMEOUT_S]', "
                f"'wait file PATH [TIMEOUT_S]', or 'sleep SECONDS'"
            ) from None
    return tuple(steps)


def _seconds(text: str, where: str) -> float:
    """A duration in [0, MAX_SECONDS] s; anything else (NaN, inf, negative) is refused."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError from None
    if not 0.0 <= value <= MAX_SECONDS:  # also False for NaN
        raise ScriptError(f"{where}: {text!r} seconds: allowed a number in [0, {MAX_SECONDS:g}]")
    return value


def check_waypoints(steps: tuple[ScriptStep, ...], allowed: tuple[str, ...], source: str) -> None:
    """Refuse a `goto` to a waypoint the plan's mission does not have, before anything flies."""
    for s in steps:
        if s.event is Event.GOTO and s.waypoint not in allowed:
            raise ScriptError(
                f"{source}:{s.line}: goto {s.waypoint!r}: not a waypoint of the plan's mission; "
                f"allowed {list(allowed)}"
            )


def load_script(path: str | Path | None) -> tuple[ScriptStep, ...]:
    if path is None:
        return parse_script(DEFAULT_SCRIPT, "default script")
    return parse_script(read_text(path, "script", ScriptError), str(path))


async def play(runner: MissionRunner, steps: tuple[ScriptStep, ...]) -> None:
    """Send the script's commands to `runner`; returns when done or the flight is over."""
    for s in steps:
        if runner.flight_over.is_set():
            return
        await _play_step(runner, s)


async def _play_step(runner: MissionRunner, s: ScriptStep) -> None:
    """One step: a command sent, or a sleep or wait in the flight's clock."""
    if s.kind == "command":
        runner.submit(s.event, source="script", waypoint=s.waypoint)
    elif s.kind == "sleep":
        await runner.clock.sleep(s.seconds)
    elif s.kind == "wait_replan":
        await runner.next_tick()  # the GOTO before this line has been applied
        late = f"the re-plan was not ready after {s.seconds:g} s"
        if await _until(runner, s, lambda: runner.replan_status != "pending", late):
            _refuse_unless_ready(s, "re-plan", runner.replan_status)
    elif s.kind == "wait_replanner":
        late = f"the re-planner was still starting after {s.seconds:g} s"
        if await _until(runner, s, lambda: runner.replanner_status != "starting", late):
            _refuse_unless_ready(s, "re-planner", runner.replanner_status)
    elif s.kind == "wait_file":
        late = f"{s.path} was not there after {s.seconds:g} s"
        await _until(runner, s, lambda: os.path.exists(s.path), late)  # False if unreadable
    else:

        def late() -> str:
            return f"still {runner.state.value} after {s.seconds:g} s waiting for {s.state.value}"

        await _until(runner, s, lambda: runner.state is s.state, late)


async def _until(
    runner: MissionRunner, s: ScriptStep, done: Callable[[], bool], late: str | Callable[[], str]
) -> bool:
    """Poll `done()` in the flight's clock: True once it holds, False if the flight is over
    first; past `s.seconds`, ScriptTimeout saying `late` (a text, or a function giving it)."""
    deadline = runner.clock.now_s() + s.seconds
    while not done():
        if runner.flight_over.is_set():
            return False
        if runner.clock.now_s() > deadline:
            said = late() if callable(late) else late
            raise ScriptTimeout(f"script line {s.line}: {said}")
        await runner.clock.sleep(0.02)
    return True


def _refuse_unless_ready(s: ScriptStep, what: str, status: str) -> None:
    """A wait whose re-plan (re-planner) came to anything but ready stops the script."""
    if status != "ready":
        raise ScriptTimeout(f"script line {s.line}: no {what} ready ({status})")
