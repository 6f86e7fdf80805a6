"""Real PX4 on the multilift physics: four PX4 SITL instances (airframe 10016) flown by the
ground station through PX4's simulator interface, the cables felt both ways, the batteries
reported by PX4 as a power module's.

Needs GROUNDSTATION_PX4 (see tests/conftest.py); runs one at a time with the other PX4 tests.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib

import numpy as np
import pytest
from pymavlink import mavutil

from groundstation.fleet.config import load_fleet
from groundstation.flightlog.reader import read_flight
from groundstation.flightlog.ulog import read_ulog_battery
from groundstation.mission.machine import State
from groundstation.mission.records import EventKind
from groundstation.model import GRAVITY_MPS2
from groundstation.sitl.fleet import SitlFleet
from groundstation.sitl.hil.quadrotor import QuadrotorParams

from .px4_flights import FLEET, PLAN, ROOT, figures, fly_sitl, last_disarm

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4"), pytest.mark.timeout(420)]

# issue 21's bounds for the controllers designed for the vehicles: FOLLOW_TRAJ max and rms
# error (m), every cable's swing over FOLLOW_TRAJ and the HOVER after (deg); flown 0.048 and
# 0.062 m max, 1.1 and 1.5° (docs/DECISIONS.md, 2026-12-21)
VEHICLES_DESIGN_BOUNDS = (0.10, 0.05, 3.0)
LIFT_M = (0.4, 0.6)  # the 0.5 m ± 0.1 m
HOVER_THRUST_TOLERANCE = 0.10  # PX4's estimate against the weight it carries


def _hover_thrust(sitl, instance: int) -> float:
    """PX4's own hover-thrust estimate (`hover_thrust_estimate`, through px4-listener)."""
    out = subprocess.run(
        [
            str(sitl.run_dir / "bin" / "px4-listener"),
            "--instance",
            str(instance),
            "hover_thrust_estimate",
            "-n",
            "1",
        ],
        cwd=sitl.instance_of(1).work_dir,
        capture_output=True,
        text=True,
        timeout=10,
    ).stdout
    line = next(line for line in out.splitlines() if line.strip().startswith("hover_thrust:"))
    return float(line.split(":")[1])


def test_the_hardware_mission_flies_on_px4_feeling_the_cables(px4_build, tmp_path):
    """The proposed controller, designed for the vehicles as they fly, flies the hardware
    mission on four PX4 instances on the multilift physics: exit OK, all four disarmed by
    the ground station, the payload lifted 0.5 m ± 0.1 m and tracked within issue 21's
    bounds, its sector angles swinging no more than 3°; 3 s into HOVER each PX4's own
    hover-thrust estimate carries its cable: its ratio to the unloaded hover thrust (the
    airframe's weight over its rotors' thrust) is within 10 % of (m_v g + pull_down) / (m_v g);
    and the log's batteries are PX4's reports of the simulated packs: current measured,
    power within the airframe's hover range."""
    seen: dict = {}

    def in_hover(event, sitl) -> None:
        out = event.outcome
        if event.kind is EventKind.TRANSITION and out.after is State.HOVER and not seen:

            def read() -> None:
                try:
                    seen["truth"] = sitl.payload.truth()
                    seen["hover_thrust"] = [
                        _hover_thrust(sitl, px.instance) for px in sitl.instances
                    ]
                except Exception as exc:  # shown by the assertion below
                    seen["error"] = repr(exc)

            seen["timer"] = threading.Timer(3.0, read)
            seen["timer"].start()

    flight = fly_sitl(px4_build, tmp_path, physics="multilift", during=in_hover, design="vehicles")
    f = figures(flight)
    print(f"PX4 multilift flight figures: {json.dumps(f, default=str)}")
    assert f["ok"] and f["final"] == "GROUND", f
    assert all(d == "external command" for d in f["disarmed_by"]), f
    assert LIFT_M[0] < f["lift_m"] < LIFT_M[1], f
    max_m, rms_m, swing_deg = VEHICLES_DESIGN_BOUNDS
    assert f["max_err_m"] <= max_m and f["rms_err_m"] <= rms_m, f

    seen["timer"].join()
    assert "error" not in seen, seen["error"]
    vehicle = flight.config
    weight_n = vehicle.vehicle_mass_kg * GRAVITY_MPS2
    unloaded = weight_n / QuadrotorParams().vehicle.max_thrust_n  # thrust ∝ command
    pulls = [v["cable_pull_ned_n"][2] for v in seen["truth"]["vehicles"]]
    ratios = [h / unloaded for h in seen["hover_thrust"]]
    expected = [(weight_n + p) / weight_n for p in pulls]
    print(
        f"hover thrust: PX4 {seen['hover_thrust']}, ratio {ratios}, expected {expected}; "
        f"real-time factor then {seen['truth']['real_time_factor']:.2f}"
    )
    assert all(p > 1.0 for p in pulls)  # every cable carries load
    for r, e in zip(ratios, expected, strict=True):
        assert abs(r / e - 1.0) < HOVER_THRUST_TOLERANCE, (ratios, expected)

    log = read_flight(flight.log_path)
    for slot, battery in log.batteries.items():
        current = np.asarray(battery.current_a)
        power = current * np.asarray(battery.voltage_v)
        assert np.all(np.isfinite(current)) and current.max() > 5.0, (slot, current)
        assert 100.0 < power.max() < 400.0, (slot, power.max())

    # Table 5 of FOLLOW_TRAJ from the vehicles' own ULogs agrees with the MCAP's telemetry's
    # within 2 % on total power and power spread (a flight that completes; the killed
    # flight's below holds total power only).
    out = tmp_path / "ulog_report"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "report",
            str(flight.log_path),
            "--ulog-dir",
            str(flight.ulog_dir),
            "--json",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    table = json.loads(done.stdout)
    ulog, mcap = table["log"], table["compare"]
    print(
        f"PX4 ULog vs MCAP, FOLLOW_TRAJ: total {ulog['avg_total_power_w']:.2f} / "
        f"{mcap['avg_total_power_w']:.2f} W, spread {ulog['avg_power_std_w']:.3f} / "
        f"{mcap['avg_power_std_w']:.3f} W"
    )
    for key in ("avg_total_power_w", "avg_power_std_w"):
        assert ulog[key] == pytest.approx(mcap[key], rel=0.02), (key, table)
    tracking = mcap["tracking"]
    print(f"swing: {tracking['swing_deg']} deg at {tracking['swing_peak_hz']} Hz")
    assert max(tracking["swing_deg"]) <= swing_deg, tracking


def test_the_sitl_command_runs_px4_on_the_multilift_physics_and_stops_clean(px4_build, tmp_path):
    """`groundstation sitl --physics multilift`: four PX4 on the simulator, a fleet file with
    a real payload source and the fleet's airframe; PX4 reports the simulated battery on its
    API link (voltage of a full 3S pack, the avionics' current on the ground, not −1); Ctrl-C
    stops every PX4 and the simulator."""
    run_dir = tmp_path / "run"
    sitl = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sitl",
            "--px4",
            str(px4_build.binary.parents[1]),
            "--physics",
            "multilift",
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
        fleet = tomllib.loads((run_dir / "fleet.toml").read_text())
        assert fleet["payload"]["virtual"] is False and fleet["airframe"]["mass_kg"] == 1.5
        api = mavutil.mavlink_connection(fleet["vehicles"][0]["url"].replace("udpin://", "udpin:"))
        battery = api.recv_match(type="BATTERY_STATUS", blocking=True, timeout=10)
        api.close()
        assert battery is not None, "".join(lines)
        volts = sum(v for v in battery.voltages if v != 65535) / 1000.0
        assert 12.0 < volts < 12.7 and 0.3 < battery.current_battery / 100.0 < 2.0, battery
    finally:
        sitl.send_signal(2)
        rest = sitl.communicate(timeout=60)[0]
    assert sitl.returncode == 0 and "stopped: every PX4 instance" in rest, rest
    leftover = subprocess.run(["pgrep", "-af", str(run_dir)], capture_output=True, text=True)
    assert not leftover.stdout.strip(), leftover.stdout
    # PX4's logger wrote a ULog per instance from boot, with the fleet's topic list
    # (firmware_params/logger_topics.txt): every battery sample the simulator sent (10 Hz),
    # PX4's default profile would keep one each 200 ms
    for k in range(4):
        ulogs = sorted((run_dir / f"px4-{k}" / "log").rglob("*.ulg"))
        out = (run_dir / f"px4-{k}" / "px4.out").read_text()
        assert len(ulogs) == 1 and "topics from logger_topics.txt" in out, (ulogs, out[-2000:])
        b = read_ulog_battery(ulogs[0])
        assert b.system_id == k + 1 and b.rate_hz == pytest.approx(10.0, rel=0.05), b.rate_hz
        assert 12.0 < b.voltage_v[-1] < 12.7 and 0.3 < b.current_a[-1] < 2.0


def test_a_px4_killed_in_follow_traj_falls_and_the_others_land(px4_build, tmp_path):
    """Vehicle 2's PX4 is SIGKILLed 2 s into FOLLOW_TRAJ: its simulator link closes, its
    motors stop and it falls with its cable; the ground station sees the link lost (SAFETY)
    and lands the other three, each disarmed by the ground station."""
    killed: list[float] = []

    def kill_in_follow(event, sitl) -> None:
        out = event.outcome
        if event.kind is EventKind.TRANSITION and out.after is State.FOLLOW_TRAJ and not killed:
            killed.append(1.0)
            threading.Timer(2.0, sitl.kill_vehicle, args=(2,)).start()

    flight = fly_sitl(px4_build, tmp_path, physics="multilift", during=kill_in_follow)
    f = figures(flight)
    print(f"PX4 multilift flight figures: {json.dumps(f, default=str)}")
    assert killed and not f["ok"] and f["final"] == "GROUND", f
    assert any("vehicle2" in s for s in f["safety"]) and f["unreachable"] == ("vehicle2",), f
    others = [d for k, d in enumerate(f["disarmed_by"]) if k != 1]
    assert all(d == "external command" for d in others), f
    # Table 5 from the vehicles' own ULogs (vehicle 2's cut short by its SIGKILL) beside the
    # one from the MCAP's telemetry: total power within 2 % over the whole flight and over
    # FOLLOW_TRAJ (2 s, to the kill). The power spread of this flight is printed, not held:
    # it is about 1 W over the whole flight (mostly on the ground) and set by the take-off
    # step and the kill, where each sample's instant matters (the ULog's from PX4's clock,
    # the telemetry's from its arrival), and a killed PX4's ULog loses the logger's unwritten
    # buffer, its tail without telemetry twins to pin its clock (measured in five runs: whole
    # flight −4.9 to +13 %, FOLLOW_TRAJ −4.7 to +7.3 %). The 2 % on total power and spread of
    # flights that complete is measured in groundstation/report/README.md.
    tables = {}
    for extra in ([], ["--whole-flight"]):
        out = tmp_path / f"report{len(extra)}"
        argv = [
            "report",
            str(flight.log_path),
            "--ulog-dir",
            str(flight.ulog_dir),
            "--json",
            "--out",
            str(out),
            *extra,
        ]
        done = subprocess.run(
            [sys.executable, "-m", "groundstation", *argv],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        table = tables[len(extra)] = json.loads(done.stdout)
        ulog, mcap = table["log"], table["compare"]
        print(
            f"PX4 ULog vs MCAP {ulog['segment']}: total {ulog['avg_total_power_w']:.2f} / "
            f"{mcap['avg_total_power_w']:.2f} W, spread {ulog['avg_power_std_w']:.3f} / "
            f"{mcap['avg_power_std_w']:.3f} W, {ulog['duration_s']:.2f} / "
            f"{mcap['duration_s']:.2f} s; ULogs {json.dumps(table['ulogs'])}"
        )
        assert all(u["rate_hz"] == pytest.approx(10.0, rel=0.05) for u in table["ulogs"])
        assert all(u["residual_a"] < 0.3 for u in table["ulogs"]), table["ulogs"]
    whole, follow = tables[1], tables[0]
    for table in (whole, follow):
        assert table["log"]["avg_total_power_w"] == pytest.approx(
            table["compare"]["avg_total_power_w"], rel=0.02
        ), table
    assert follow["ulogs"][1]["samples"] < follow["ulogs"][0]["samples"]  # cut by the kill


GROUND_Z_M = -0.3  # NED: a vehicle or the payload (0.16 m above ground at rest) is down above this


def _all_down(sitl, timeout_s: float) -> tuple[float | None, dict, str]:
    """Wait until the simulator has every vehicle disarmed: the seconds it took (None: not
    within `timeout_s`), its truth then (the vehicles and the payload, NED), and the end of
    the output of each PX4 still armed."""
    t0 = time.monotonic()
    while True:
        truth = sitl.payload.truth()
        armed = [k for k, v in enumerate(truth["vehicles"]) if v["armed"]]
        if not armed or time.monotonic() - t0 >= timeout_s:
            tails = "".join(
                f"\nPX4 of vehicle{k + 1}:\n{sitl.instances[k].output()[-3000:]}" for k in armed
            )
            return (None if armed else time.monotonic() - t0), truth, tails
        time.sleep(0.5)


def _landed(truth: dict) -> bool:
    heights = [v["pos_ned_m"][2] for v in truth["vehicles"]] + [truth["payload"]["pos_ned_m"][2]]
    return all(z > GROUND_Z_M for z in heights)


def test_one_vehicle_s_link_cut_in_follow_traj_ends_with_all_four_and_the_payload_down(
    px4_build, tmp_path
):
    """Vehicle 3's radio dies 2 s into FOLLOW_TRAJ (its API link silent both ways; its PX4
    flies on): the ground station sees the link lost (SAFETY) and lands the other three; vehicle 3
    falls back on PX4's offboard-loss Land (COM_OBL_RC_ACT 4) and disarms itself on landing;
    in the end every vehicle is disarmed and on the ground with the payload, and the log is
    complete."""
    cut: list[float] = []
    down: dict = {}

    def cut_in_follow(event, sitl) -> None:
        out = event.outcome
        if event.kind is EventKind.TRANSITION and out.after is State.FOLLOW_TRAJ and not cut:
            cut.append(time.monotonic())
            threading.Timer(2.0, sitl.cut_link, args=(3,)).start()

    def watch_the_landing(sitl) -> None:
        down["after_s"], down["truth"], down["px4"] = _all_down(sitl, 90.0)

    flight = fly_sitl(
        px4_build,
        tmp_path,
        physics="multilift",
        during=cut_in_follow,
        after=watch_the_landing,
        radios=True,
    )
    f = figures(flight)
    print(
        f"PX4 multilift link-cut figures: {json.dumps(f, default=str)}; all disarmed "
        f"{down['after_s']} s after the ground station's flight ended"
    )
    assert down["after_s"] is not None, f"still armed: {down['truth']}{down['px4']}"
    assert cut and not f["ok"] and f["final"] == "GROUND", f
    assert any("vehicle3" in s for s in f["safety"]) and f["unreachable"] == ("vehicle3",), f
    assert f["disarmed_by"][2] == "landing", f  # PX4's own land detector
    assert all(d == "external command" for k, d in enumerate(f["disarmed_by"]) if k != 2), f
    assert _landed(down["truth"]), down["truth"]
    log = read_flight(flight.log_path)
    assert log.complete and any(a.fields["monitor"] == "LINK_LOST" for a in log.alarms)


def test_the_ground_station_killed_in_follow_traj_leaves_px4_to_land_all_and_a_log(
    px4_build, tmp_path
):
    """`groundstation fly --fleet` SIGKILLed 2 s into FOLLOW_TRAJ: each PX4 loses its
    offboard setpoints and lands on its own (COM_OBL_RC_ACT 4), disarming itself on
    landing; the payload comes down with them; the log of the killed flight reads up to
    the kill and reports."""
    with SitlFleet(px4_build, load_fleet(FLEET), physics="multilift") as sitl:
        fly = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "groundstation",
                "fly",
                "--headless",
                "--fleet",
                str(sitl.fleet_path),
                "--plan",
                str(PLAN),
                "--log-dir",
                str(tmp_path),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        lines = []
        try:
            for line in fly.stdout:
                lines.append(line)
                if "[FOLLOW_TRAJ] transition" in line:
                    break
            assert fly.poll() is None, "".join(lines)
            time.sleep(2.0)
            kill_ns = time.time_ns()
            fly.kill()
        finally:
            fly.kill()
            lines.append(fly.communicate(timeout=30)[0])
        after_s, truth, px4_tails = _all_down(sitl, 90.0)
        disarmed = [last_disarm(px4.output()) for px4 in sitl.instances]
    print(
        f"PX4 multilift ground-station kill: all disarmed {after_s} s after the kill, "
        f"by {disarmed}; truth {json.dumps(truth)}"
    )
    assert after_s is not None, f"still armed: {truth}{px4_tails}"
    assert fly.returncode == -signal.SIGKILL, "".join(lines)
    assert disarmed == ["landing"] * 4, disarmed
    assert _landed(truth), truth
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert not log.complete and 0.0 <= (kill_ns - log.end_utc_ns) / 1e9 <= 1.5
    assert [e.fields["to_state"] for e in log.transitions] == ["TAKE_OFF", "HOVER", "FOLLOW_TRAJ"]
    shown = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "report",
            str(log_path),
            "--json",
            "--out",
            str(tmp_path / "report"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert shown.returncode == 0, shown.stdout + shown.stderr
    report = json.loads(shown.stdout)  # FOLLOW_TRAJ up to the kill, from PX4's batteries
    assert not report["complete"] and 400.0 < report["avg_total_power_w"] < 1600.0, report
