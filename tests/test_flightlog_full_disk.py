"""A flight log on a filesystem too small for it: refused before arming when the space is
short, an alarm (and the flight flown on) when the disk fills in the air.

Each case is a tmpfs of a chosen size mounted in the test's temporary directory (root only:
CI runs as root), flown once through `groundstation fly --headless --mock`; a third writes a
synthetic flight through the recorder onto a small tmpfs, with no vehicles.
"""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main as groundstation_main
from groundstation.fleet.config import load_fleet
from groundstation.flightlog import read_flight
from groundstation.flightlog.recorder import RecorderError
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.mission.preflight import check_log_space, log_bytes_needed
from groundstation.planning.planfile import load_plan
from tests.simtime_support import TRACKING_BOUNDS_M

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
FLEET = ROOT / "missions" / "fleet.toml"
NO_SPACE = "[Errno 28] No space left on device"


@pytest.fixture
def tmpfs(tmp_path):
    """`tmpfs(size_bytes)`: a fresh tmpfs of that size mounted under `tmp_path`, unmounted
    when the test ends."""
    mounted: list[Path] = []

    def mount(size_bytes: int) -> Path:
        if os.geteuid() != 0:
            pytest.fail("the full-disk tests mount a tmpfs: run them as root (CI does)")
        where = tmp_path / f"tmpfs{len(mounted)}"
        where.mkdir()
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size_bytes}", "tmpfs", str(where)],
            check=True,
            capture_output=True,
            text=True,
        )
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", str(where)], check=True, capture_output=True, text=True)


def _plan():
    return load_plan(PLAN, load_fleet(FLEET).model)


def _needed_bytes() -> int:
    return log_bytes_needed(_plan(), 50.0)


def _fill(directory: Path) -> None:
    """Write zeros into `directory` until its filesystem is full."""
    with open(directory / "filler", "wb", buffering=0) as f:
        block = bytes(1 << 16)
        try:
            while True:
                f.write(block)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc


def _follow_on_disk(path: Path) -> bool:
    """The log being written at `path` holds, as far as it reads, the FOLLOW_TRAJ transition
    and cable commands after it."""
    try:
        log = read_flight(path)
    except Exception:  # read while a chunk is being written: looked at again
        return False
    follow = [e.utc_ns for e in log.transitions if e.fields["to_state"] == "FOLLOW_TRAJ"]
    return bool(follow) and bool((log.cable.utc_ns >= follow[0]).any())


def _fly(log_dir: Path, stderr_path: Path, on_line=None) -> tuple[int, list[str]]:
    """`groundstation fly --headless --mock` (the default script) logging to `log_dir`;
    `on_line(line)` sees each stdout line as it comes. Returns (exit code, stdout lines)."""
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "groundstation",
                "fly",
                "--headless",
                "--mock",
                "--plan",
                str(PLAN),
                "--log-dir",
                str(log_dir),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
        lines = []
        try:
            for line in proc.stdout:
                lines.append(line)
                if on_line is not None:
                    on_line(line)
            rc = proc.wait(60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return rc, lines


def test_the_log_space_check_names_the_directory_the_bytes_and_the_rule(tmpfs):
    plan = _plan()
    needed = log_bytes_needed(plan, 50.0)
    assert log_bytes_needed(plan, 100.0) == pytest.approx(2 * needed, abs=1)
    for size, ok in ((needed // 2, False), (needed + (1 << 20), True)):
        where = tmpfs(size)
        st = os.statvfs(where)
        check = check_log_space(where / "flight.mcap", None, plan, 50.0)
        free = st.f_bavail * st.f_frsize
        assert (check.ok, free >= needed) == (ok, ok), (check, free)
        assert check.name == "log space" and check.reason == (
            f"{where}: {free} bytes free, {needed} needed (1336 B/tick × 50 Hz × (10.5 s plan + "
            "120 s take-off, hover, landing) × 2)"
        ), check.reason
    error = OSError(errno.ENOSPC, "No space left on device")
    failed = check_log_space(where / "flight.mcap", error, plan, 50.0)  # a recorder already down
    assert (
        not failed.ok
        and failed.reason == f"flight log {where / 'flight.mcap'} has failed: {NO_SPACE}"
    )


@pytest.mark.wall_s(6)
@pytest.mark.timeout(60)
def test_a_full_disk_stops_the_recorder_cleanly_and_leaves_a_readable_log(tmpfs):
    """The writer's ENOSPC is its error (no traceback from its thread); close() says it in
    one line naming the log; the file reads up to the last chunk written."""
    # 128 KiB: full about 3.5 s into the paced flight (256 KiB: 7.5 s); the writer goes on
    # failing to the flight's end, and close() raises
    path = tmpfs(128 * 1024) / "synthetic.mcap"
    duration_s = 6.0
    thread_errors = []
    hook, threading.excepthook = threading.excepthook, thread_errors.append
    try:
        with pytest.raises(RecorderError) as failed:
            write_synthetic_flight(path, duration_s=duration_s, paced=True)
    finally:
        threading.excepthook = hook
    assert not thread_errors, thread_errors
    message = str(failed.value)
    assert "\n" not in message and str(path) in message and NO_SPACE in message, message
    log = read_flight(path)
    assert not log.complete and log.metadata is not None
    span_s = (log.end_utc_ns - log.start_utc_ns) / 1e9
    assert 0.5 < span_s < duration_s, span_s  # some flushes made it, the flight's end did not
    assert len(log.payload.utc_ns) > 0 and len(log.cable.utc_ns) > 0


@pytest.mark.wall_s(8)
@pytest.mark.timeout(120)
def test_short_space_refuses_the_take_off_naming_the_space(tmpfs, tmp_path, capsys):
    needed = _needed_bytes()
    log_dir = tmpfs(needed // 4)
    rc, lines = _fly(log_dir, tmp_path / "stderr.txt")
    out, err = "".join(lines), (tmp_path / "stderr.txt").read_text()
    assert rc == 1, out + err
    check = next(line for line in lines if "preflight: log space:" in line)
    free = int(re.search(r": (\d+) bytes free, (\d+) needed", check).group(1))
    assert " ! " in check and f"{log_dir}: {free} bytes free, {needed} needed" in check, check
    assert free < needed
    assert f"TAKE_OFF from script: refuse (preflight failed: log space: {log_dir}" in out, out
    assert "action: arm" not in out, out  # nothing was sent an arm command
    assert f"flight: FAILED — preflight failed: log space: {log_dir}" in out, out
    assert "Traceback" not in err, err
    (log_path,) = log_dir.glob("*.mcap")
    log = read_flight(log_path)
    assert log.complete  # the recorder did not fail: the take-off was refused in time
    assert [e.fields["check"] for e in log.preflight if not e.fields["ok"]] == ["log space"]
    assert not any(v.armed.any() for v in log.vehicles.values())
    # the report's command in this process (as `fly`'s tests call it): no interpreter to start
    code = groundstation_main(["report", str(log_path), "--out", str(tmp_path / "report")])
    report_err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in report_err, report_err
    assert report_err.count("\n") == 1 and str(log_path) in report_err, report_err


@pytest.mark.wall_s(45)
@pytest.mark.timeout(180)
def test_a_disk_filling_in_flight_is_an_alarm_and_the_flight_goes_on(tmpfs, tmp_path, capsys):
    """The disk is filled once the log on disk holds FOLLOW_TRAJ's first cable commands:
    an alarm within 1 s of the failed write, the flight flown to its landing (the whole plan,
    tracked within the hardware mission's bounds: the real-time flight that holds them), the
    summary, one clean line about the log, exit 1, and a log that reads and reports."""
    log_dir = tmpfs(_needed_bytes() + (2 << 20))
    seen: dict[str, float] = {}

    def on_line(line: str) -> None:
        if "transition: HOVER → FOLLOW_TRAJ" in line and "filled_s" not in seen:
            (log,) = log_dir.glob("*.mcap")
            deadline = time.monotonic() + 10
            # FOLLOW_TRAJ's first cable commands on disk (two flushes after the transition's
            # line were not: a loaded run's writer was behind, its log ended before them)
            while not _follow_on_disk(log) and time.monotonic() < deadline:
                time.sleep(0.05)
            _fill(log_dir)
            seen["filled_s"], seen["filled_utc_ns"] = time.monotonic(), time.time_ns()
        elif "alarm: RECORDER_FAILED" in line and "alarm_s" not in seen:
            seen["alarm_s"] = time.monotonic()

    rc, lines = _fly(log_dir, tmp_path / "stderr.txt", on_line)
    out, err = "".join(lines), (tmp_path / "stderr.txt").read_text()
    (log_path,) = log_dir.glob("*.mcap")
    assert "filled_s" in seen and "alarm_s" in seen, out + err
    (alarm,) = [line for line in lines if "alarm: RECORDER_FAILED" in line]
    print(f"disk full → alarm line read {seen['alarm_s'] - seen['filled_s']:.3f} s; {alarm}")
    assert "[FOLLOW_TRAJ" in alarm and "stay (the flight goes on unrecorded)" in alarm, alarm
    assert f"flight log {log_path} stopped" in alarm and NO_SPACE in alarm, alarm
    delay_s = float(re.search(r"stopped (\d+\.\d+) s ago", alarm).group(1))
    assert delay_s <= 1.0, alarm  # the first tick after the failed write; ticks are 20 ms
    after = out[out.index(alarm) :]
    for transition in ("FOLLOW_TRAJ → HOVER", "HOVER → LANDING", "LANDING → GROUND"):
        assert f"transition: {transition}" in after, out
    assert "SAFETY" not in out, out
    assert "flight: OK — landed" in out and "ticks: " in out, out  # the summary
    tracking = re.search(r"tracking error over FOLLOW_TRAJ: max (\S+) m, rms (\S+) m", out)
    max_bound, rms_bound = TRACKING_BOUNDS_M["ldp"]
    assert tracking, out
    assert float(tracking[1]) <= max_bound and float(tracking[2]) <= rms_bound, tracking[0]
    assert rc == 1, out + err
    assert err.strip() == (
        f"groundstation fly: {log_path}: flight recorder failed: {NO_SPACE}; "
        "the log holds the flight up to the failure"
    ), err

    log = read_flight(log_path)
    assert not log.complete and log.metadata is not None
    follow = next(e.utc_ns for e in log.transitions if e.fields["to_state"] == "FOLLOW_TRAJ")
    assert follow < log.end_utc_ns <= seen["filled_utc_ns"]
    in_follow = log.cable.utc_ns >= follow
    assert in_follow.any() and np.isfinite(log.cable.tensions_n[in_follow]).all()

    capsys.readouterr()  # the alarm's delay printed above
    code = groundstation_main(
        ["report", str(log_path), "--json", "--out", str(tmp_path / "report")]
    )
    report_out, report_err = capsys.readouterr()
    assert code == 0 and "Traceback" not in report_err, report_err
    figures = json.loads(report_out)
    assert figures["complete"] is False and figures["segment"] == "FOLLOW_TRAJ", figures
    assert 0.0 < figures["duration_s"] <= (log.end_utc_ns - follow) / 1e9 + 1e-6, figures
