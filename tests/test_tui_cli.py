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


def _descendants(pid: int) -> dict[int, str]:
    """Live descendants of `pid`: {pid: command line}."""
    parents, cmdlines = {}, {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdlines[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = {}, [pid]
    while frontier:
        parent = frontier.pop()
        for child, ppid in parents.items():
            if ppid == parent and child not in found:
                found[child] = cmdlines[child].replace(b"\0", b" ").decode(errors="replace")
                frontier.append(child)
    return found


def _parent(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_fly_mock_ui_starts_shows_ground_and_quits():
    leader, follower = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "150", "LINES": "50"}
    plan = ROOT / "missions" / "plans" / "hardware.plan.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "fly", "--mock", "--plan", str(plan),
         "--no-gamepad"],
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
        mocks = [p for p, cmd in _descendants(proc.pid).items() if "groundstation mock" in cmd]
        assert len(mocks) == 1, _descendants(proc.pid)
        assert _parent(mocks[0]) != proc.pid  # the flight side's child, not the UI's
        os.write(leader, b"q")
        assert proc.wait(20) == 0
        assert not _alive(mocks[0]), "the mock outlived the session"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(leader)
