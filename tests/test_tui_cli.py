"""`groundstation fly --mock` (no --headless) in a pseudo-terminal: the UI comes up over the
mock (started by the flight side), shows the ground state, keeps MAVSDK's log lines off the
terminal, and quits on `q`, the mock with it."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
import time
from pathlib import Path

from .procfs import alive, descendants, parent

ROOT = Path(__file__).resolve().parents[1]
ANSI = re.compile(rb"\x1b\[[0-9;?<>=]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\x1b[=>]")


def _read_until(fd: int, pattern: bytes, timeout_s: float, seen: bytearray) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                seen += os.read(fd, 65536)
            except OSError:
                return False
            if pattern in ANSI.sub(b"", bytes(seen)):
                return True
    return False


def test_fly_mock_ui_starts_shows_ground_and_quits(tmp_path):
    leader, follower = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "150", "LINES": "50"}
    plan = ROOT / "missions" / "plans" / "hardware.plan.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "fly", "--mock", "--plan", str(plan),
         "--no-gamepad", "--log-dir", str(tmp_path)],
        stdin=follower, stdout=follower, stderr=follower, cwd=ROOT, env=env, close_fds=True,
    )  # fmt: skip
    os.close(follower)
    seen = bytearray()
    try:
        assert _read_until(leader, b"controller ldp ready", 60, seen), bytes(seen)[-3000:]
        text = ANSI.sub(b"", bytes(seen)).decode("utf-8", "replace")
        assert "GROUND" in text and "allowed now:" in text and "hardware" in text
        assert "New system on" not in text.split("event log")[0]  # only inside the log panel
        assert "starting the SITL mock" in text  # by the flight side, which owns it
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
