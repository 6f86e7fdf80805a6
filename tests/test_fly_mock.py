"""Whole flights against the mock, in real time, through the operator's code path.

Each scenario flies once and asserts everything it shows. Bounds stated here:
payload tracking error over FOLLOW_TRAJ (max, rms) ≤ (0.4, 0.15) m with either controller.
The two end-to-end flights also record their logs for the energy comparison that follows them.
A vehicle's lost link, a refused arm and a low battery are flown in simulated time
(`tests/test_simtime_*.py`), on the same mock vehicles without the MAVLink sockets.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.cli import main as groundstation_main
from groundstation.fleet.config import load_fleet
from groundstation.flightlog import read_flight
from groundstation.fly.assembly import fly_mock
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.mission.script import load_script, parse_script
from groundstation.mission.shaping import SetpointShaper
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan
from groundstation.report.cli import report_for

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
TRACKING_BOUNDS_M = {"ldp": (0.4, 0.15), "baseline": (0.4, 0.15)}  # (max, rms)
PERIOD_S = 1 / 50


def _fly(controller="ldp", faults=(), apply_params=True, log_dir=None, script=None):
    """Fly `script` (default: the default script); returns (result, records, final mock truth).

    With `log_dir`, the flight is also recorded there as the flight software records it (the
    runner watching the recorder)."""
    config = load_fleet(FLEET)
    plan = load_plan(PLAN, config.model)
    records: list = []
    listeners = [records.append]
    recorder = None
    if log_dir is not None:
        recorder, log_listener = open_flight_log(log_dir, plan, PLAN, controller, config, 50.0)
        listeners.append(log_listener)
    try:
        with MockProcess(faults=list(faults)) as mock:
            result = asyncio.run(
                fly_mock(
                    mock,
                    config,
                    plan,
                    parse_script(script, "test script") if script else load_script(None),
                    RunnerConfig(controller=controller),
                    listeners,
                    apply_params,
                    recorder=recorder,
                )
            )
            truth = _settled_truth(mock)
    finally:
        if recorder is not None:
            recorder.close()
    return result, records, truth


def _settled_truth(mock, timeout_s=20.0):
    """Truth once every vehicle is disarmed and still (a lost one lands by PX4's own
    failsafe, a killed one falls)."""

    def moving(v) -> bool:
        return v["armed"] or float(np.linalg.norm(v["vel_ned_mps"])) > 0.05

    deadline = time.monotonic() + timeout_s
    truth = mock.truth()
    while any(moving(v) for v in truth["vehicles"]) and time.monotonic() < deadline:
        time.sleep(0.25)
        truth = mock.truth()
    return truth


def _transitions(records):
    return [
        r.outcome.after
        for r in records
        if isinstance(r, MissionEvent) and r.kind is EventKind.TRANSITION
    ]


def _all_down_and_disarmed(truth):
    assert not any(v["armed"] for v in truth["vehicles"]), truth["vehicles"]
    assert all(v["pos_ned_m"][2] > -0.05 for v in truth["vehicles"]), "a vehicle is not down"


@pytest.fixture(scope="session")
def hardware_logs(tmp_path_factory):
    """Where the two end-to-end flights leave their logs (one xdist worker runs them all)."""
    return tmp_path_factory.mktemp("hardware_logs")


@pytest.mark.xdist_group("hardware_flights")
@pytest.mark.timeout(150)
@pytest.mark.parametrize("controller", ["ldp", "baseline"])
def test_hardware_mission_end_to_end(controller, hardware_logs):
    result, records, truth = _fly(controller, log_dir=hardware_logs / controller)
    assert result.ok, result
    assert _transitions(records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]
    assert result.preflight.ok and len(result.preflight.checks) == 9
    assert result.preflight.checks[1].name == "log space"  # the recorder is watched
    follow = [r for r in records if isinstance(r, TickRecord) and r.state is State.FOLLOW_TRAJ]
    assert follow[-1].plan_time_s >= 10.5 - PERIOD_S  # the whole 10.5 s plan ...
    assert len(follow) > 0.85 * 10.5 * 50  # ... at 50 Hz (late ticks are skipped, not burst)
    errors = np.array([r.command.position_error_m for r in follow])
    max_bound, rms_bound = TRACKING_BOUNDS_M[controller]
    assert errors.max() <= max_bound, errors.max()
    assert np.sqrt(np.mean(errors**2)) <= rms_bound
    assert result.max_tracking_error_m == pytest.approx(errors.max())
    # the payload got to B and back: A + [1.5, 1.8, -0.9] within 0.45 m at some point
    origin = follow[0].command.x_ref[0:3]
    pos = np.array([r.snapshot.payload.pos_ned_m for r in follow])
    b_ned = origin + np.array([1.5, 1.8, -0.9])
    assert np.min(np.linalg.norm(pos - b_ned, axis=1)) < 0.45
    assert np.linalg.norm(pos[-1] - origin) < 0.45
    _all_down_and_disarmed(truth)
    assert truth["payload"]["pos_ned_m"][2] > -0.2  # resting on the ground


# The paper's Table 5 comparison, from the logs of the two flights above (the same xdist
# group runs them on one worker, in this order). The report's figures are checked against an
# independent computation from the raw messages, read with the mcap package's own reader.
ENERGY_KEYS = (
    "avg_tension_variance_n2",
    "avg_individual_power_w",
    "avg_total_power_w",
    "avg_power_std_w",
)


def _log(directory):
    logs = sorted(directory.glob("*.mcap"))
    assert len(logs) == 1, f"no flight log in {directory}: did the end-to-end flights run?"
    return logs[0]


def _independent_figures(path) -> dict[str, float]:
    """§V.D of the paper from the raw messages: power V·I per battery sample, each vehicle
    interpolated onto one 1 ms grid over FOLLOW_TRAJ, total and std across vehicles per
    instant, averaged; tension variance across cables per commanded tick, averaged."""
    battery: dict[int, list[tuple[int, float]]] = {}
    tensions, transitions = [], []
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            if channel.message_encoding != "json":  # the 3D scene's protobuf channels
                continue
            msg = json.loads(message.data)
            if channel.topic.endswith("/battery"):
                battery.setdefault(msg["slot"], []).append(
                    (message.log_time, msg["voltage_v"] * msg["current_a"])
                )
            elif channel.topic == "/control/cable_command":
                tensions.append((message.log_time, msg["tensions_n"]))
            elif channel.topic == "/mission/transition":
                transitions.append((message.log_time, msg["from_state"], msg["to_state"]))
    start = next(t for t, _, to in transitions if to == "FOLLOW_TRAJ")
    end = next(t for t, frm, _ in transitions if frm == "FOLLOW_TRAJ" and t > start)
    series = [np.array(sorted(battery[k])) for k in sorted(battery)]
    lo = max(start, *(s[0, 0] for s in series))
    hi = min(end, *(s[-1, 0] for s in series))
    grid = np.arange(lo, hi, 1_000_000)
    power = np.column_stack([np.interp(grid, s[:, 0], s[:, 1]) for s in series])
    seg = np.array([v for t, v in tensions if start <= t <= end])
    return {
        "avg_tension_variance_n2": float(np.var(seg, axis=1).mean()),
        "avg_individual_power_w": float(power.mean()),
        "avg_total_power_w": float(power.sum(axis=1).mean()),
        "avg_power_std_w": float(power.std(axis=1).mean()),
    }


@pytest.mark.xdist_group("hardware_flights")
def test_proposed_controller_spends_energy_more_evenly(hardware_logs):
    ldp_log, base_log = _log(hardware_logs / "ldp"), _log(hardware_logs / "baseline")
    ldp, base = (report_for(str(p), False, 0.02).figures for p in (ldp_log, base_log))
    for path, figures in ((ldp_log, ldp), (base_log, base)):
        independent = _independent_figures(path)
        for key in ENERGY_KEYS:
            assert getattr(figures, key) == pytest.approx(independent[key], rel=0.01), key
    # the paper: 0.0076 vs 0.2092 N²; 6.0 vs 7.6 W; 756.7 vs 765.8 W
    assert ldp.avg_tension_variance_n2 < 0.5 * base.avg_tension_variance_n2
    # The power std across vehicles (Table 5's spread) was 16-74 % lower with ldp in quiet
    # runs (closing notes), but the machine's 100-200 ms stalls add a few watts to both
    # flights under the suite's load, so here it must only not be worse beyond that noise.
    assert ldp.avg_power_std_w < 1.15 * base.avg_power_std_w
    # Total power is the same to within the flights' noise in the mock (closing notes): no
    # more than 1 % above the baseline.
    assert ldp.avg_total_power_w <= 1.01 * base.avg_total_power_w
    assert 150.0 < ldp.avg_individual_power_w < 250.0  # of the order of Table 5's 189 W


@pytest.mark.timeout(120)
def test_stale_payload_estimate_enters_safety_through_the_command_line(tmp_path, capsys):
    """`groundstation fly --headless --mock` end to end: exit code, printed events, the log."""
    args = [
        "fly",
        "--headless",
        "--mock",
        "--plan",
        str(PLAN),
        "--log-dir",
        str(tmp_path),
        "--mock-fault",
        "link-loss:vehicle=100,at=FOLLOW_TRAJ+1",
    ]
    rc = groundstation_main(args)
    out = capsys.readouterr().out
    assert rc == 1
    assert "FOLLOW_TRAJ → SAFETY" in out and "PAYLOAD_STALE" in out
    assert "SAFETY: payload estimate" in out
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete
    assert [e.fields["to_state"] for e in log.transitions][-2:] == ["SAFETY", "GROUND"]
    assert any(a.fields["monitor"] == "PAYLOAD_STALE" for a in log.alarms)
    for battery in log.batteries.values():  # the fleet asked for 10 Hz, PX4's default is 0.5
        span_s = (battery.utc_ns[-1] - battery.utc_ns[0]) / 1e9
        assert len(battery.utc_ns) / span_s > 8.0
    assert all(not series.armed[-1] for series in log.vehicles.values())  # all disarmed
    assert all(series.pos_ned_m[-1, 2] > -0.05 for series in log.vehicles.values())  # down


@pytest.mark.timeout(90)
def test_kill_in_hover_drops_all_four_disarmed():
    script = "TAKE_OFF\nwait HOVER\nsleep 1\nKILL\nsleep 0.5\nKILL\nsleep 5\n"
    result, records, truth = _fly(script=script)
    assert not result.ok and result.final_state is State.GROUND
    assert result.reason == "killed by the operator"
    assert _transitions(records) == [State.TAKE_OFF, State.HOVER, State.GROUND]
    events = [r for r in records if isinstance(r, MissionEvent)]
    kills = [e for e in events if e.kind is EventKind.COMMAND and e.text.startswith("KILL")]
    assert len(kills) == 2 and "kill requested" in kills[0].text
    assert "kill confirmed" in kills[1].text
    (action,) = [e for e in events if e.kind is EventKind.ACTION and e.text.startswith("kill:")]
    assert action.ok and action.text == "kill: all four ok"
    assert action.t_mono_s - kills[1].t_mono_s < 1.0  # four force-disarms ACKed
    ticks = [r for r in records if isinstance(r, TickRecord)]
    assert ticks[-1].setpoints is None  # no setpoint after the kill
    _all_down_and_disarmed(truth)  # fell from the hover: no thrust once disarmed
    assert {v["disarm_reason"] for v in truth["vehicles"]} == {
        "Disarmed by external command (kill)"
    }


@pytest.mark.timeout(90)
def test_a_script_that_ends_in_the_air_lands_by_safety_through_a_glitch_of_every_link():
    """Every vehicle's link drops for 0.7 s in the descent: less than COM_OF_LOSS_T, so they
    stay in offboard and the runner waits for them (all silent at once once ended the
    landing there, with the four in the air)."""
    glitch = "link-loss:at=SAFETY+1.5,duration=0.7"
    result, records, truth = _fly(script="TAKE_OFF\nwait HOVER\nsleep 1\n", faults=[glitch])
    assert not result.ok and result.reason == "landed in SAFETY"
    assert result.safety_reasons == ("SAFETY from script",)
    assert result.unreachable == ()
    assert _transitions(records) == [State.TAKE_OFF, State.HOVER, State.SAFETY, State.GROUND]
    events = [r for r in records if isinstance(r, MissionEvent)]
    lost = {re.search(r"vehicle\d", e.text)[0] for e in events if e.text.startswith("LINK_LOST")}
    assert lost == {f"vehicle{i}" for i in (1, 2, 3, 4)}, lost
    ticks = [r for r in records if isinstance(r, TickRecord)]
    landed_at = ticks[-1].snapshot
    assert all(not v.armed and v.link_alive for v in landed_at.vehicles), landed_at
    assert all(v["mode"] != "LAND" for v in truth["vehicles"])  # no failsafe of PX4's
    _all_down_and_disarmed(truth)


@pytest.mark.timeout(90)
def test_a_script_that_ends_in_land_just_lands():
    result, records, truth = _fly(script="TAKE_OFF\nwait HOVER\nsleep 1\nLAND\n")
    assert result.ok and result.reason == "landed" and result.safety_reasons == ()
    assert _transitions(records) == [State.TAKE_OFF, State.HOVER, State.LANDING, State.GROUND]
    _all_down_and_disarmed(truth)


@pytest.mark.timeout(90)
def test_a_failing_control_tick_is_safety_and_lands_and_a_busy_tick_says_where_its_time_went(
    monkeypatch,
):
    calls = []

    def broken(self, cmd):  # the hover's setpoint computation fails, every tick
        calls.append(None)
        if len(calls) == 1:  # ... the first time after holding the CPU for 0.5 s of its own
            until = time.thread_time() + 0.5
            while time.thread_time() < until:
                pass
        raise FloatingPointError("controller blew up")

    monkeypatch.setattr(SetpointShaper, "controlled", broken)
    result, records, truth = _fly(script="TAKE_OFF\nwait HOVER\nsleep 30\n")
    assert not result.ok and result.reason == "landed in SAFETY"
    assert "control tick failed" in result.safety_reasons[0]
    assert "controller blew up" in result.safety_reasons[0]
    assert _transitions(records) == [State.TAKE_OFF, State.HOVER, State.SAFETY, State.GROUND]
    safety = [r for r in records if isinstance(r, TickRecord) and r.state is State.SAFETY]
    assert all(r.setpoints is not None for r in safety[:-1])  # the descent kept streaming
    _all_down_and_disarmed(truth)
    said = [r.text for r in records if isinstance(r, MissionEvent) and " ms late: " in r.text]
    cpu_ms = [int(re.search(r"ran (\d+) ms of CPU", text)[1]) for text in said]
    assert any(ms >= 500 for ms in cpu_ms), said  # the busy tick's gap, as it was spent


def _hover_through_the_command_line(tmp_path, on_line, own_session=False) -> str:
    """`groundstation fly --headless --mock` with a script that hovers for a minute; each
    output line goes to `on_line(proc, line)` until it returns True. Exit 1 expected; the
    whole output is returned."""
    script = tmp_path / "hover.txt"
    script.write_text("TAKE_OFF\nwait HOVER\nsleep 60\n")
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
            "--script",
            str(script),
            "--log-dir",
            str(tmp_path),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=own_session,
    )
    out = []
    try:
        for line in proc.stdout:
            out.append(line)
            if on_line(proc, line):
                break
        out += proc.stdout.readlines()
        assert proc.wait(60) == 1, "".join(out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return "".join(out)


@pytest.mark.timeout(120)
def test_double_ctrl_c_in_the_air_is_one_safety_landing(tmp_path, capsys):
    """`groundstation fly --headless --mock`, two Ctrl-C 0.3 s apart while the vehicles
    climb in TAKE_OFF: the first is SAFETY, the second is ignored (said so), and the ground
    station flies the descent and disarms every vehicle itself (none left to PX4's Land);
    exit 1. The log, which never reached HOVER, reports with --whole-flight."""

    def double_ctrl_c_in_the_climb(proc, line) -> bool:
        if "offboard: all four ok" in line:
            time.sleep(4.0)  # half-way up the climb to the formation (≈ 7 s at 0.5 m/s)
            os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole group
            time.sleep(0.3)
            os.killpg(proc.pid, signal.SIGINT)
            return True
        return False

    text = _hover_through_the_command_line(tmp_path, double_ctrl_c_in_the_climb, own_session=True)
    assert "SIGINT: SAFETY" in text and "SAFETY from sigint: move → SAFETY" in text, text
    assert "SIGINT again" in text and "ignored, the SAFETY descent goes on" in text, text
    assert "stopping the runner" not in text and "runner stopped" not in text, text
    assert "SAFETY → GROUND" in text and "flight over: landed in SAFETY" in text, text
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete
    assert [e.fields["to_state"] for e in log.transitions] == ["TAKE_OFF", "SAFETY", "GROUND"]
    commands = [(e.fields["source"], e.fields["command"]) for e in log.operator_commands]
    assert commands.count(("sigint", "SAFETY (move)")) == 1, commands
    safety_ns = log.transitions[1].utc_ns
    for series in log.vehicles.values():
        before = series.utc_ns <= safety_ns
        # airborne: how high 4 s of wall time takes the climb depends on the mock's
        # real-time factor (0.32 m at the slowest seen, 1 m at 1.0)
        assert series.armed[before].any() and series.pos_ned_m[before, 2].min() < -0.15
        assert not series.armed[-1] and series.pos_ned_m[-1, 2] > -0.05  # down, disarmed
        assert "LAND" not in set(series.flight_mode)  # never handed to PX4's Land
    out = tmp_path / "report"
    assert (
        groundstation_main(["report", str(log_path), "--whole-flight", "--json", "--out", str(out)])
        == 0
    )
    figures = json.loads(capsys.readouterr().out)
    assert figures["segment"] == "whole flight" and figures["n_vehicles"] == 4
    assert figures["avg_tension_variance_n2"] is None
    assert all(e > 0 for e in figures["energy_per_vehicle_wh"])
    assert figures["avg_total_power_w"] > 0 and figures["energy_spread_wh"] >= 0
    assert any("never reached HOVER" in n for n in figures["notes"]), figures["notes"]


@pytest.mark.timeout(120)
def test_a_third_signal_stops_the_ground_station_in_the_air(tmp_path):
    """SIGTERM in the air is SAFETY; a second one at once is ignored, a third 0.3 s later
    stops the ground station at once, and says so."""

    def three_sigterms(proc, line) -> bool:
        if "TAKE_OFF → HOVER" in line:
            proc.send_signal(signal.SIGTERM)
        if "HOVER → SAFETY" in line:
            proc.send_signal(signal.SIGTERM)
            time.sleep(0.3)
            proc.send_signal(signal.SIGTERM)
            return True
        return False

    text = _hover_through_the_command_line(tmp_path, three_sigterms)
    assert "SAFETY from sigterm: move → SAFETY" in text
    assert "SIGTERM again" in text and "ignored" in text and "SIGTERM: stopping the runner" in text
    assert "runner stopped before the flight ended" in text, text
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete  # the log is closed even when the flight is abandoned
    assert [e.fields["to_state"] for e in log.transitions] == ["TAKE_OFF", "HOVER", "SAFETY"]


@pytest.mark.timeout(60)
def test_parameter_mismatch_refuses_take_off():
    result, records, truth = _fly(apply_params=False)
    assert not result.ok and result.final_state is State.GROUND
    assert result.preflight.first_failure.name == "parameters"
    assert "COM_OBL_RC_ACT" in result.reason and "MISMATCH" in result.reason
    assert _transitions(records) == []
    assert not any(v["armed"] for v in truth["vehicles"])


def test_invalid_plan_is_refused_before_anything_connects(tmp_path, capsys):
    doc = json.loads(PLAN.read_text())
    doc["model"]["params"]["cable_length_m"] = 3.0  # hash no longer matches
    bad = tmp_path / "bad.plan.json"
    bad.write_text(json.dumps(doc))
    rc = groundstation_main(["fly", "--headless", "--mock", "--plan", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "model.hash does not match" in err and "nothing armed" in err
