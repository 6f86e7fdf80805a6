"""What the tests of a flight's own links share: a forged vehicle, a flight watched line by
line, and the commands that must be refused while it flies."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
PX4_AUTO_LAND = (4 << 16) | (6 << 24)  # custom_mode of PX4's AUTO.LAND
DISARMED_BASE_MODE = 29  # PX4's base_mode when disarmed (custom mode enabled)


def hover_script(release: Path, hold_s: float = 300) -> str:
    """Take off, follow the plan, hover until `release` exists (the commands refused beside
    the flight, and the forged vehicle, take what time the machine gives them; at most
    `hold_s`), land."""
    steps = [
        "TAKE_OFF",
        "wait HOVER",
        "sleep 2",
        "FOLLOW",
        "wait FOLLOW_TRAJ",
        "wait HOVER",
        f"wait file {release} {hold_s:g}",
        "LAND",
        "wait GROUND",
    ]
    return "\n".join(steps) + "\n"


class Spoofer:
    """HEARTBEATs at 10 Hz from a socket of its own to `port`, claiming to be system
    `system_id`'s autopilot, disarmed, in AUTO.LAND; the source it sends from is `address`."""

    def __init__(self, port: int, system_id: int = 1) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self.address = self._sock.getsockname()
        encoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._beat = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            DISARMED_BASE_MODE,
            PX4_AUTO_LAND,
            mavlink.MAV_STATE_STANDBY,
            3,
        ).pack(encoder)
        self._target = ("127.0.0.1", port)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = 0

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self._sock.sendto(self._beat, self._target)
            self.sent += 1

    def __enter__(self) -> Spoofer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._sock.close()


class WatchedFlight:
    """`groundstation fly --headless ARGS`, its output read line by line on a thread."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "groundstation", "fly", "--headless", *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line)
                self._changed.notify_all()

    def wait_for(self, text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not any(text in line for line in self.lines):
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return False
                self._changed.wait(min(left, 0.5))
        return True

    @property
    def output(self) -> str:
        with self._changed:
            return "".join(self.lines)

    def finish(self, timeout_s: float) -> int:
        try:
            code = self.proc.wait(timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5)
        return code


def groundstation(*args: str, timeout_s: float = 60, nice: int = 0) -> subprocess.CompletedProcess:
    """Run a `groundstation` command to its end; `nice` lowers its CPU priority."""
    return all_at_once({"": list(args)}, timeout_s, nice)[""]


def all_at_once(
    commands: dict[str, list[str]], timeout_s: float = 60, nice: int = 0
) -> dict[str, subprocess.CompletedProcess]:
    """Start every `groundstation` command at once and wait for them all; `nice` lowers
    their CPU priority."""
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", "groundstation", *argv],
            cwd=ROOT,
            text=True,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=(lambda: os.nice(nice)) if nice else None,
        )
        for name, argv in commands.items()
    }
    done = {}
    try:
        for name, proc in procs.items():
            out, err = proc.communicate(timeout=timeout_s)
            done[name] = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return done


def summary_figures(output: str) -> tuple[float, float]:
    """(max, rms) payload tracking error over FOLLOW_TRAJ from a flight summary, m."""
    line = next(x for x in output.splitlines() if x.startswith("payload tracking error"))
    words = line.replace(",", "").split()
    return float(words[words.index("max") + 1]), float(words[words.index("rms") + 1])
