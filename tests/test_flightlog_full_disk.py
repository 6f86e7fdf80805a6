"""A flight log on a filesystem too small for it: refused before arming when the space is
short, an alarm (and the flight flown on) when the disk fills in the air.

Each case is a tmpfs of a chosen size mounted in the test's temporary directory (root only:
CI runs as root). The short space is flown once through `groundstation fly --headless
--mock`; the disk filling in FOLLOW_TRAJ is the whole default script in simulated time (the
runner and recorder `fly` uses, the simulated clock held while the disk fills and the writer
fails), and what the command line does with a failed log (the alarm's line, the summary, the
line on stderr, exit 1) a real-time climb and landing with the disk filled at its take-off;
a synthetic flight is written through the recorder onto a small tmpfs, with no vehicles.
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
from groundstation.flightlog.recorder import DEFAULT_FLUSH_INTERVAL_S, RecorderError
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.mission.machine import State
from groundstation.mission.preflight import check_log_space, log_bytes_needed
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import EventKind, TickRecord
from groundstation.mission.script import load_script
from groundstation.planning.planfile import load_plan
from groundstation.simtime.flight import fly_simulated, load_inputs
from tests.simtime_support import (
    PERIOD_S,
    TRACKING_BOUNDS_M,
    assert_all_down_and_disarmed,
    events,
    transitions,
)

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


def _fly(
    log_dir: Path, stderr_path: Path, on_line=None, script: Path | None = None
) -> tuple[int, list[str]]:
    """`groundstation fly --headless --mock` (`script`, default: the default script) logging
    to `log_dir`; `on_line(line)` sees each stdout line as it comes. Returns (exit code,
    stdout lines)."""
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
                *(["--script", str(script)] if script else []),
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


def _fly_simulated_filling_the_disk(log_dir: Path, after_s: float) -> dict:
    """The default script in simulated time, recorded into `log_dir` as `fly` records it; at
    the first FOLLOW_TRAJ tick `after_s` (flight time) into FOLLOW_TRAJ, with the log on disk
    holding FOLLOW_TRAJ's first cable commands, the disk is filled. From then on each tick is
    held (the simulated clock still) until the writer has failed, or for two of its flush
    intervals: a flush with nothing new, or a chunk that fits in the log file's last page,
    does not fail, and the next tick's records then go to the disk. What the flight and the
    recorder's close() left, the filling tick's simulated time and UTC, and those of the
    tick that first saw the writer failed."""
    config, plan = load_inputs(FLEET, PLAN)
    recorder, log_listener = open_flight_log(log_dir, plan, PLAN, "ldp", config, 50.0)
    seen: dict = {}

    def fill_then_hold(record) -> None:
        if not isinstance(record, TickRecord) or "failed_s" in seen:
            return
        t_s, utc_ns = record.snapshot.t_mono_s, record.snapshot.t_utc_ns
        if "filled_s" not in seen:
            if record.state is not State.FOLLOW_TRAJ:
                return
            seen.setdefault("follow_s", t_s)
            if t_s < seen["follow_s"] + after_s:
                return
            # the writer flushes every flush interval of the wall's time: held as long as a loaded
            # machine could need, the verdict is the writer's, not the machine's speed
            deadline = time.monotonic() + 60
            while not _follow_on_disk(recorder.path) and time.monotonic() < deadline:
                time.sleep(0.05)
            _fill(log_dir)
            seen["filled_s"], seen["filled_utc_ns"] = t_s, utc_ns
        held_until = time.monotonic() + 2 * DEFAULT_FLUSH_INTERVAL_S
        while recorder.error is None and time.monotonic() < held_until:
            time.sleep(0.01)
        if recorder.error is not None:
            seen["failed_s"], seen["failed_utc_ns"] = t_s, utc_ns

    steps = load_script(None)
    try:
        seen["flight"] = fly_simulated(
            config, plan, steps, listeners=[log_listener, fill_then_hold], recorder=recorder
        )
    finally:
        try:
            recorder.close()
        except RecorderError as exc:
            seen["close_error"] = exc
    seen["log_path"] = recorder.path
    return seen


@pytest.mark.alone  # CPU-bound for seconds: beside a real-time flight it starves it
@pytest.mark.timeout(180)
def test_a_disk_filling_in_flight_is_an_alarm_and_the_flight_goes_on(tmpfs, tmp_path, capsys):
    """Simulated time, the runner and recorder `fly` uses: the disk is filled 1 s into
    FOLLOW_TRAJ, once the log on disk holds FOLLOW_TRAJ's first cable commands. RECORDER_FAILED
    at the first tick after the writer failed (its text: within 1 s), in FOLLOW_TRAJ, the
    state kept; the flight flown to its landing (the whole plan, tracked within the hardware
    mission's bounds, no SAFETY); close() raises one line naming the log and the OS error;
    the log reads up to the failure and reports (`complete: false`, FOLLOW_TRAJ)."""
    log_dir = tmpfs(_needed_bytes() + (2 << 20))
    seen = _fly_simulated_filling_the_disk(log_dir, after_s=1.0)
    flight, log_path = seen["flight"], seen["log_path"]
    assert "filled_s" in seen and "failed_s" in seen, seen
    (alarm,) = events(flight.records, EventKind.ALARM, "RECORDER_FAILED")
    assert alarm.state is State.FOLLOW_TRAJ and alarm.outcome.after is State.FOLLOW_TRAJ, alarm
    assert "the flight goes on unrecorded" in alarm.text, alarm.text
    assert f"flight log {log_path} stopped" in alarm.text and NO_SPACE in alarm.text, alarm
    delay_s = float(re.search(r"stopped (\d+\.\d+) s ago", alarm.text).group(1))
    assert delay_s <= 1.0, alarm.text  # the runner's next tick after the failed write
    # the tick that saw the failure (the monitor may have looked before it came) or the next
    assert seen["filled_s"] <= seen["failed_s"] <= alarm.t_mono_s, (alarm, seen)
    assert alarm.t_mono_s - seen["failed_s"] <= PERIOD_S + 1e-9, (alarm, seen)
    after = [r for r in flight.records if getattr(r, "t_mono_s", -1) >= alarm.t_mono_s]
    assert transitions(after) == [State.HOVER, State.LANDING, State.GROUND]
    assert State.SAFETY not in transitions(flight.records)
    assert flight.result.ok and flight.result.reason == "landed", flight.result
    max_bound, rms_bound = TRACKING_BOUNDS_M["ldp"]
    assert flight.result.max_tracking_error_m <= max_bound, flight.result
    assert flight.result.rms_tracking_error_m <= rms_bound, flight.result
    assert_all_down_and_disarmed(flight.truth)
    message = str(seen.get("close_error"))
    assert message == f"{log_path}: flight recorder failed: {NO_SPACE}", message

    log = read_flight(log_path)
    assert not log.complete and log.metadata is not None
    follow = next(e.utc_ns for e in log.transitions if e.fields["to_state"] == "FOLLOW_TRAJ")
    assert follow < log.end_utc_ns <= seen["failed_utc_ns"]
    in_follow = log.cable.utc_ns >= follow
    assert in_follow.any() and np.isfinite(log.cable.tensions_n[in_follow]).all()

    code = groundstation_main(
        ["report", str(log_path), "--json", "--out", str(tmp_path / "report")]
    )
    report_out, report_err = capsys.readouterr()
    assert code == 0 and "Traceback" not in report_err, report_err
    figures = json.loads(report_out)
    assert figures["complete"] is False and figures["segment"] == "FOLLOW_TRAJ", figures
    assert 0.0 < figures["duration_s"] <= (log.end_utc_ns - follow) / 1e9 + 1e-6, figures


@pytest.mark.wall_s(12)
@pytest.mark.timeout(120)
def test_the_command_line_says_a_failed_log_in_one_line_and_exits_1(tmpfs, tmp_path):
    """`groundstation fly --headless --mock`, the disk filled as the take-off starts: the
    RECORDER_FAILED alarm's line (the log, the OS error, the state kept), the landing after
    it, the summary (landed), then one clean line on stderr about the log, and exit 1."""
    log_dir = tmpfs(_needed_bytes() + (2 << 20))
    alarmed = tmp_path / "alarmed"  # the script lands once the test has read the alarm
    script = tmp_path / "climb_and_land.txt"
    script.write_text(f"TAKE_OFF\nwait TAKE_OFF\nwait file {alarmed} 60\nLAND\nwait GROUND\n")

    def on_line(line: str) -> None:
        if "transition: GROUND → TAKE_OFF" in line:
            _fill(log_dir)
        elif "alarm: RECORDER_FAILED" in line:
            alarmed.touch()

    rc, lines = _fly(log_dir, tmp_path / "stderr.txt", on_line, script)
    out, err = "".join(lines), (tmp_path / "stderr.txt").read_text()
    (log_path,) = log_dir.glob("*.mcap")
    alarms = [line for line in lines if "alarm: RECORDER_FAILED" in line]
    assert len(alarms) == 1, out + err
    (alarm,) = alarms
    # in the climb, or in HOVER had the climb ended first
    assert re.search(r"\[(TAKE_OFF|HOVER)", alarm), alarm
    assert "stay (the flight goes on unrecorded)" in alarm, alarm
    assert f"flight log {log_path} stopped" in alarm and NO_SPACE in alarm, alarm
    after = out[out.index(alarm) :]
    assert re.search(r"transition: (TAKE_OFF|HOVER) → LANDING", after), out
    assert "transition: LANDING → GROUND" in after, out
    assert "SAFETY" not in out, out
    assert "flight: OK — landed" in out and "ticks: " in out, out  # the summary
    assert rc == 1, out + err
    assert err.strip() == (
        f"groundstation fly: {log_path}: flight recorder failed: {NO_SPACE}; "
        "the log holds the flight up to the failure"
    ), err
    log = read_flight(log_path)
    assert not log.complete and log.metadata is not None
