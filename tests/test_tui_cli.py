"""`groundstation fly --mock` (no --headless) in an 80×24 pseudo-terminal, read through a
terminal emulator (pyte) as the operator would see it: the UI comes up over the mock (started
by the flight side), shows GROUND with the commands allowed, four fleet rows with their
voltages and the event log's last lines, keeps MAVSDK's log lines off the terminal, and
quits on `q`, the mock with it."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pyte
import pytest

from .procfs import alive, descendants, parent
from .tui_support import fleet_rows

ROOT = Path(__file__).resolve().parents[1]
ANSI = re.compile(rb"\x1b\[[0-9;?<>=]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\x1b[=>]")
COLS, ROWS = 80, 24
LOG_LINE = re.compile(r"^ (\d\d:\d\d:\d\d\.\d\d) (\S+) +(.*\S)")
READY = re.compile(r"(\d\d:\d\d:\d\d\.\d\d) info +controller ldp ready")


class Terminal:
    """The pseudo-terminal's leader side: everything read goes through a COLS×ROWS VT
    emulator (the screen) and is kept raw (to search what was ever written)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.screen = pyte.Screen(COLS, ROWS)
        self.stream = pyte.ByteStream(self.screen)
        self.raw = bytearray()
        self.ready_at: str | None = None  # when the runner said it was ready (log time)

    def lines(self) -> list[str]:
        return list(self.screen.display)

    def read_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.fd], [], [], 0.2)
            if ready:
                try:
                    data = os.read(self.fd, 65536)
                except OSError:
                    return False
                self.raw += data
                self.stream.feed(data)
            if predicate(self):
                return True
        return False

    def text(self) -> str:
        """Everything ever written, escape sequences removed."""
        return ANSI.sub(b"", bytes(self.raw)).decode("utf-8", "replace")


def _log_title(lines: list[str]) -> int | None:
    """The row of the event log panel's title rule."""
    return next((i for i, line in enumerate(lines) if line.startswith("─event log")), None)


def _log_lines(lines: list[str]) -> list[re.Match]:
    """The event log panel's lines: below its title, above the footer."""
    title = _log_title(lines)
    return [m for line in lines[title + 1 : -1] if (m := LOG_LINE.match(line))]


def _ready(term: Terminal) -> str | None:
    """Once the screen shows four fleet rows and at least four log lines, and the runner's
    ready line was written (it may have scrolled out of the log since): that line's time."""
    lines = term.lines()
    if _log_title(lines) is None:
        return None
    log = _log_lines(lines)
    term.ready_at = term.ready_at or next(
        (m[1] for m in log if m[2] == "info" and m[3].startswith("controller ldp ready")), None
    )
    if term.ready_at is None and (found := READY.search(term.text())):
        term.ready_at = found[1]  # drawn and scrolled out between two reads
    return term.ready_at if len(fleet_rows(lines)) >= 4 and len(log) >= 4 else None


@pytest.mark.wall_s(8)
def test_fly_mock_ui_at_80x24_shows_ground_commands_fleet_and_log_then_quits(tmp_path):
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLS, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["TERM"] = "xterm-256color"  # the size comes from the terminal itself
    plan = ROOT / "missions" / "plans" / "hardware.plan.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "fly",
            "--mock",
            "--plan",
            str(plan),
            "--no-gamepad",
            "--log-dir",
            str(tmp_path),
        ],
        stdin=follower,
        stdout=follower,
        stderr=follower,
        cwd=ROOT,
        env=env,
        close_fds=True,
    )
    os.close(follower)
    term = Terminal(leader)
    try:
        shown = term.read_until(_ready, 90)  # the flight side connects, then starts a runner
        lines = term.lines()
        screen = "\n".join(lines)
        assert shown, f"{screen}\n--- written so far:\n{term.text()[-3000:]}"
        assert lines[0].startswith("─mission") and lines[-1].startswith("n next"), screen
        assert any(line.startswith("  GROUND ") for line in lines), screen
        assert any(line.startswith(" allowed now: [t] TAKE_OFF  [k] KILL  ") for line in lines)
        assert any(line.startswith(" plan: hardware (10.5 s)  ") for line in lines), screen
        rows = fleet_rows(lines)
        assert [int(m["veh"]) for m in rows] == [1, 2, 3, 4], screen
        assert all(m["armed"] == "disarmed" and 10.0 < float(m["volts"]) < 17.0 for m in rows)
        log = _log_lines(lines)
        assert len(log) >= 4, screen  # the newest last, in time order: the latest lines
        assert [m[1] for m in log] == sorted(m[1] for m in log), screen
        assert log[-1][1] >= _ready(term), screen
        # MAVSDK's own lines only ever went into the log panel, never onto the terminal.
        assert not any("New system on" in line for line in lines[: _log_title(lines)])
        assert "New system on" not in term.text().split("event log")[0]
        assert "starting the SITL mock" in term.text()  # by the flight side, which owns it
        mocks = [p for p, cmd in descendants(proc.pid).items() if "groundstation mock" in cmd]
        assert len(mocks) == 1, descendants(proc.pid)
        assert parent(mocks[0]) != proc.pid  # the flight side's child, not the UI's
        os.write(leader, b"q")
        try:
            assert proc.wait(20) == 0
        except subprocess.TimeoutExpired:  # say where the shutdown hung
            side = (tmp_path / "flight_side.out").read_text()
            raise AssertionError(f"no exit 20 s after q; the flight side said:\n{side}") from None
        assert not alive(mocks[0]), "the mock outlived the session"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(leader)
