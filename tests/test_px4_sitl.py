"""Real PX4: four PX4 SITL vehicles (SIH) with the virtual payload, flown end to end.

Needs a PX4 SITL build named by GROUNDSTATION_PX4 (`.ci/run` points it at ../shared/px4-sitl);
without it these tests are skipped, saying so. They run one at a time (xdist group `px4`):
four PX4 instances are about half a core.
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from groundstation.flightlog.ulog import read_ulog_battery
from groundstation.mission.machine import State
from groundstation.mission.records import EventKind
from groundstation.px4 import NAVIGATION_PARAMS, SIH_PARAMS, SIMULATOR_PARAMS
from groundstation.sitl.fleet import spawn_points_ned_m

from .links_held import WatchedFlight, all_at_once, hover_script, summary_figures
from .px4_flights import PLAN, ROOT, figures, fly_sitl, last_disarm
from .test_tui_cli import ANSI

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4"), pytest.mark.timeout(420)]

TRACKING_MAX_M = 0.8  # the hardware fleet's limits.tracking_error_max_m: SAFETY beyond it
# The 0.5 m lift as PX4 SITL flies it: off the ground, and not dragged up by a cable-pull
# feed-forward the virtual payload does not pull back (1.87–2.08 m once). SIH vehicles end
# the lift 0.1–0.2 m off their height setpoints, and the payload bounces on soft cables:
# lifts of 0.24–0.78 m measured.
LIFT_RANGE_M = (0.15, 0.8)
BOOT_PARAMS = {**SIMULATOR_PARAMS, **NAVIGATION_PARAMS["mocap"], **SIH_PARAMS}  # `sitl`'s


def _event_time(out: str, text: str) -> float:
    """The time (s) of the printed event line holding `text`."""
    line = next(line for line in out.splitlines() if text in line)
    return float(line.split(" s ")[0])


def _show(figures: dict) -> str:
    """A flight's figures, whole, for an assertion message."""
    return json.dumps(figures, default=str)


def _by_ground_station(flight_or_disarms) -> bool:
    return all(d == "external command" for d in flight_or_disarms)


def test_cli_flies_px4_lands_every_vehicle_and_reports(px4_build, tmp_path):
    """`groundstation fly --headless --sitl` with the proposed controller on a formation
    spawn: exit 0, the payload lifted and tracked within bounds, each vehicle disarmed by the
    ground station, the log written and reported (power not measured: SIH has no current)."""
    run_dir = tmp_path / "sitl"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "fly",
            "--headless",
            "--sitl",
            str(px4_build.binary.parents[1]),
            "--sitl-run-dir",
            str(run_dir),
            "--plan",
            str(PLAN),
            "--log-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        cwd=ROOT,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-4000:]
    assert "flight: OK — landed" in out
    lifted = float(out.split("payload lifted ")[1].split(" m")[0])
    down = _event_time(out, "transition: HOVER → LANDING")
    landed = _event_time(out, "transition: LANDING → GROUND")
    print(
        f"PX4 CLI flight: lifted {lifted} m, LAND to all disarmed {landed - down:.1f} s; "
        + out[out.index("payload tracking error") :].splitlines()[0]
    )
    assert LIFT_RANGE_M[0] < lifted < LIFT_RANGE_M[1], out
    tracking = out.split("over FOLLOW_TRAJ: max ")[1]
    assert float(tracking.split(" m")[0]) < TRACKING_MAX_M
    outputs = [p.read_text() for p in sorted(run_dir.glob("px4-*/px4.out"))]
    assert len(outputs) == 4 and _by_ground_station(last_disarm(o) for o in outputs), [
        last_disarm(o) for o in outputs
    ]
    for k in range(1, 5):
        assert f"vehicle{k}: disarmed on the ground" in out
    assert "(landed in SAFETY)" not in out and "PX4's Land" not in out
    log = next(tmp_path.glob("*.mcap"))
    report = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "report",
            str(log),
            "--json",
            "--out",
            str(tmp_path / "report"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert report.returncode == 0, report.stderr
    table = json.loads(report.stdout)
    assert table["avg_total_power_w"] is None  # SIH reports current -1: not a figure
    assert any("power not measured" in n for n in table["notes"])
    assert any("virtual payload" in n for n in table["notes"])
    assert 0 <= table["avg_tension_variance_n2"] < 0.5
    # each PX4's ULog copied beside the log; SIH's -1 A is said to be no current sensor
    ulogs = sorted(log.with_name(log.stem + "_ulog").rglob("*.ulg"))
    assert f"PX4 ULogs: {log.with_name(log.stem + '_ulog')}" in out and len(ulogs) == 4, out
    assert sorted(read_ulog_battery(u).system_id for u in ulogs) == [1, 2, 3, 4]
    report = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "report",
            str(log),
            "--ulog-dir",
            str(log.with_name(log.stem + "_ulog")),
            "--out",
            str(tmp_path / "ulog_report"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert report.returncode == 2 and "no current sensor" in report.stderr, report.stderr


def test_baseline_flies_px4_from_one_spawn_point(px4_build, tmp_path):
    """The baseline controller, all four vehicles starting at one point: the same mission
    completes and every vehicle is disarmed by the ground station."""
    flight = fly_sitl(px4_build, tmp_path, controller="baseline", spawn="same")
    f = figures(flight)
    print(f"PX4 flight figures: {_show(f)}")  # pytest -s shows them: the closing note's table
    assert f["ok"] and f["final"] == "GROUND", _show(f)
    assert LIFT_RANGE_M[0] < f["lift_m"] < LIFT_RANGE_M[1], _show(f)
    assert f["max_err_m"] < TRACKING_MAX_M, _show(f)
    assert _by_ground_station(f["disarmed_by"]), _show(f)
    assert flight.log_path.is_file()


def test_gps_navigated_px4_flies_in_frames_reconciled_from_their_origins(px4_build, tmp_path):
    """PX4's own GPS navigation, spawned on the formation spots: each EKF starts its frame at
    its own first fix, and the fleet carries each vehicle into the payload's frame by its
    GPS_GLOBAL_ORIGIN. The offsets found are the spawn points; the flight gets the payload up
    and ends on the ground, every vehicle disarmed by the ground station, whether or not
    GPS-grade navigation kept the payload within the SITL fleet's 1.2 m bound."""
    flight = fly_sitl(px4_build, tmp_path, navigation="gps")
    f = figures(flight)
    print(f"PX4 flight figures: {_show(f)}")  # pytest -s shows them: the closing note's table
    offsets = np.array(flight.frame_offsets_ned_m)
    spots = np.array(spawn_points_ned_m(flight.config, "formation"))
    assert offsets.shape == (4, 3), _show(f)
    relative = (offsets[:, :2] - offsets[0, :2]) - (spots - spots[0])
    # Each origin is a first GPS fix, noisy (0.46–0.63 m off the spots in a loaded run); frames
    # taken as one would be off by a whole spacing between spots, at least twice this bound.
    spacing = min(np.linalg.norm(a - b) for i, a in enumerate(spots) for b in spots[i + 1 :])
    assert np.linalg.norm(relative, axis=1).max() < spacing / 2, (offsets.tolist(), _show(f))
    assert f["final"] == "GROUND" and f["lift_m"] is not None, _show(f)
    assert all(s.startswith("payload") and "reference" in s for s in f["safety"]), _show(f)
    assert _by_ground_station(f["disarmed_by"]), _show(f)


def test_a_px4_killed_in_follow_traj_is_safety_and_the_others_land(px4_build, tmp_path):
    """Vehicle 2's PX4 dies 2 s into FOLLOW_TRAJ: its link is lost, SAFETY, and the other
    three land and are disarmed by the ground station."""
    killed: list[float] = []

    def kill_in_follow(event, sitl) -> None:
        out = event.outcome
        if event.kind is EventKind.TRANSITION and out.after is State.FOLLOW_TRAJ and not killed:
            killed.append(time.monotonic())
            threading.Timer(2.0, sitl.kill_vehicle, args=(2,)).start()

    flight = fly_sitl(px4_build, tmp_path, during=kill_in_follow)
    f = figures(flight)
    print(f"PX4 flight figures: {_show(f)}")  # pytest -s shows them: the closing note's table
    assert killed and not f["ok"] and f["final"] == "GROUND", _show(f)
    assert any("vehicle2" in s for s in f["safety"]), _show(f)
    assert f["unreachable"] == ("vehicle2",), _show(f)
    others = [d for k, d in enumerate(f["disarmed_by"]) if k != 1]
    assert _by_ground_station(others), _show(f)


def test_the_virtual_payload_going_silent_is_safety_and_all_land(px4_build, tmp_path):
    """The payload estimate stops 2 s into HOVER (its link down; the vehicles' motion capture
    goes on): SAFETY (payload stale), and all four land and are disarmed by the ground
    station."""
    stopped: list[float] = []

    def stop_in_hover(event, sitl) -> None:
        out = event.outcome
        if event.kind is EventKind.TRANSITION and out.after is State.HOVER and not stopped:
            stopped.append(time.monotonic())
            threading.Timer(2.0, sitl.silence_payload).start()

    flight = fly_sitl(
        px4_build,
        tmp_path,
        script="TAKE_OFF\nwait HOVER\nsleep 10\nFOLLOW\nwait GROUND 120\n",
        during=stop_in_hover,
    )
    f = figures(flight)
    print(f"PX4 flight figures: {_show(f)}")  # pytest -s shows them: the closing note's table
    assert stopped and not f["ok"] and f["final"] == "GROUND", _show(f)
    assert any("payload" in s for s in f["safety"]), _show(f)
    assert _by_ground_station(f["disarmed_by"]), _show(f)


def test_the_operator_ui_flies_px4_sitl_in_a_pty(px4_build, tmp_path):
    """`groundstation fly --sitl` with the UI in a terminal: the flight side starts the PX4
    vehicles, the screen shows GROUND with the four vehicles' voltages, `q` ends the session
    and every PX4 it started with it."""
    leader, follower = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "150", "LINES": "50"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "fly",
            "--sitl",
            str(px4_build.binary.parents[1]),
            "--plan",
            str(PLAN),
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
    seen = bytearray()
    try:
        assert _read_until(leader, b"controller ldp ready", 120, seen), bytes(seen)[-3000:]
        _read_until(leader, b"no such text: read the screen for a few seconds", 3, seen)
        text = ANSI.sub(b"", bytes(seen)).decode("utf-8", "replace")
        assert "GROUND" in text and "PX4 SITL up" in text
        volts = re.findall(r"\b1[0-7]\.\d", text.split("PX4 SITL up")[-1])  # SIH: 11.x V
        assert len(volts) >= 4, text[-3000:]
        px4s = _px4_processes()
        assert len(px4s) >= 4
        os.write(leader, b"q")
        assert _exit_code_reading(leader, proc, 60) == 0
        deadline = time.monotonic() + 10
        while set(_px4_processes()) & set(px4s) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not set(_px4_processes()) & set(px4s), "PX4 outlived the session"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(leader)


def _read_until(fd: int, pattern: bytes, timeout_s: float, seen: bytearray) -> bool:
    """Read the terminal into `seen` until `pattern` shows (escape codes stripped)."""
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


def _exit_code_reading(fd: int, proc: subprocess.Popen, timeout_s: float) -> int | None:
    """Wait for `proc` to exit, reading its terminal meanwhile (a full pty blocks the UI)."""
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        _read_until(fd, b"\x00never", 0.5, bytearray())
    return proc.poll()


def _px4_processes() -> list[int]:
    out = subprocess.run(["pgrep", "-f", "bin/px4 -d"], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


@pytest.mark.timeout(600)  # the commands beside its flight take what a loaded machine gives
def test_the_sitl_command_s_fleet_is_checked_by_params_and_held_by_its_flight(px4_build, tmp_path):
    """`groundstation sitl --no-params` boots PX4 with its own defaults; `params check` on
    its fleet file names the differences (no payload needed), `params apply` writes them
    and prints no library chatter on stdout, and the check then passes. That fleet file is
    then flown, and once FOLLOW_TRAJ has begun `params check` and a second `fly` beside it
    are refused, naming the flight, which lands every vehicle, exit 0."""
    run_dir = tmp_path / "run"
    sitl = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sitl",
            "--px4",
            str(px4_build.binary.parents[1]),
            "--run-dir",
            str(run_dir),
            "--no-params",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
    )
    try:
        lines = []
        for line in sitl.stdout:
            lines.append(line)
            if "Ctrl-C stops" in line:
                break
        fleet = run_dir / "fleet.toml"
        assert fleet.is_file(), "".join(lines)

        def params(action: str) -> subprocess.CompletedProcess:
            return subprocess.run(
                [sys.executable, "-m", "groundstation", "params", action, str(fleet)],
                capture_output=True,
                text=True,
                timeout=120,
                cwd=ROOT,
            )

        before = params("check")
        assert before.returncode == 1 and "COM_OBL_RC_ACT" in before.stdout, before.stdout
        applied = params("apply")
        assert applied.returncode == 0, applied.stdout + applied.stderr
        assert applied.stdout.strip().splitlines() == ["88/88 parameters as in the files"]
        assert params("check").returncode == 0
        # what no firmware file holds, set at boot: the simulator's and mocap navigation's
        for sysid in (v["system_id"] for v in tomllib.loads(fleet.read_text())["vehicles"]):
            booted = {name: _px4_param(run_dir, sysid - 1, name) for name in BOOT_PARAMS}
            assert booted == BOOT_PARAMS, (sysid, booted)
        _flight_keeps_its_links(fleet, tmp_path)
    finally:
        sitl.send_signal(2)
        rest = sitl.communicate(timeout=30)[0]
    assert "stopped: every PX4 instance" in rest
    assert not any(str(run_dir) in cmd for cmd in _px4_cmdlines())


def _flight_keeps_its_links(fleet, tmp_path) -> None:
    """Fly `fleet`; once FOLLOW_TRAJ has begun, `params check` and a second `fly` must be
    refused naming the flight (PID and command), and the flight must land, exit 0."""
    script = tmp_path / "hover.txt"
    release = tmp_path / "release"
    script.write_text(hover_script(release))
    flight = WatchedFlight(
        [
            "--fleet",
            str(fleet),
            "--plan",
            str(PLAN),
            "--script",
            str(script),
            "--log-dir",
            str(tmp_path / "logs"),
        ]
    )
    try:
        assert flight.wait_for("HOVER → FOLLOW_TRAJ", 150), flight.output
        holder = f"PID {flight.proc.pid} ({Path(sys.executable).name} -m groundstation fly"
        refused = all_at_once(
            {
                "params check": ["params", "check", str(fleet)],
                "a second fly": [
                    "fly",
                    "--headless",
                    "--fleet",
                    str(fleet),
                    "--plan",
                    str(PLAN),
                    "--log-dir",
                    str(tmp_path / "second"),
                ],
            },
            timeout_s=240,
            nice=19,
        )
        for name, out in refused.items():
            assert out.returncode == 1 and holder in out.stderr, (name, out.stderr)
        assert not (tmp_path / "second").exists()
        assert "LANDING" not in flight.output, "the flight was landing before the refusals"
        release.touch()
        code = flight.finish(150)
    finally:
        if flight.proc.poll() is None:
            flight.proc.kill()
    out = flight.output
    peak_m, rms_m = summary_figures(out)
    print(f"\nPX4 FOLLOW_TRAJ beside the refused commands: max {peak_m:.3f} m, rms {rms_m:.3f} m")
    assert code == 0 and "flight: OK — landed" in out and "LINK_LOST" not in out, out
    assert peak_m < TRACKING_MAX_M


def _px4_param(run_dir, instance: int, name: str) -> float:
    """A parameter of PX4 instance `instance` of a `groundstation sitl` run, from PX4's shell."""
    out = subprocess.run(
        [str(run_dir / "bin" / "px4-param"), "--instance", str(instance), "show", name],
        cwd=run_dir / f"px4-{instance}",
        capture_output=True,
        text=True,
        timeout=10,
    ).stdout
    fields = next(line.split() for line in out.splitlines() if name in line.split())
    return float(fields[fields.index(":") + 1])


def _px4_cmdlines() -> list[str]:
    out = subprocess.run(["pgrep", "-af", "bin/px4 -d"], capture_output=True, text=True).stdout
    return out.splitlines()
