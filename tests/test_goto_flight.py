"""GOTO in the air against the mock: A → B, a gust during the hold at B, a re-plan to C (in
no segment of the plan) from the measured state, flown, landed; the log and the report.

One flight through `groundstation fly --headless --mock`, everything it shows asserted.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.flightlog import read_flight
from groundstation.flightlog.schemas import PAYLOAD_STATE_FIELDS
from groundstation.mission.goto import STALE_POSITION_M
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "missions" / "plans" / "goto-demo.plan.json"
# The gust starts 1.5 s into the hold at B (the plan lasts 5.5 s) and blows east for 12 s:
# through the re-plan and the flight to C, a steady push the re-plan starts from.
GUST = "gust:value=2.5,dir=90,at=FOLLOW_TRAJ+7,duration=12"
SCRIPT = """\
TAKE_OFF
wait HOVER
wait replanner 120  # niced, it builds its NLP late on a loaded machine
FOLLOW
wait FOLLOW_TRAJ
wait HOVER      # at B
sleep 4         # the gust has pushed the payload east of B
goto C
wait replan 20
FOLLOW
wait FOLLOW_TRAJ
wait HOVER      # at C
LAND
wait GROUND
"""


def _state12(obj: dict) -> np.ndarray:
    return np.array([v for f in PAYLOAD_STATE_FIELDS for v in obj[f]], dtype=float)


@pytest.fixture(scope="module")
def goto_flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("goto")
    script = tmp / "goto.txt"
    script.write_text(SCRIPT)
    done = subprocess.run(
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
            str(tmp),
            "--mock-fault",
            GUST,
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    (log_path,) = tmp.glob("*_goto-demo_ldp.mcap")
    return done, log_path, tmp


@pytest.mark.timeout(300)
def test_a_re_plan_to_c_from_the_gust_pushed_state_is_flown_logged_and_reported(goto_flight):
    done, log_path, tmp = goto_flight
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-4000:]
    assert "flight: OK — landed" in out
    assert "re-planner ready: GOTO to A, B, C" in out
    assert "GOTO from script: stay (re-planning from here): to C" in out
    assert "re-plan to C: " in out and "; FOLLOW flies it" in out

    log = read_flight(log_path)
    assert log.complete
    flown, replan = log.plans  # the loaded plan at the first FOLLOW, the re-plan at the second
    assert (flown.fields["label"], flown.fields["replanned"]) == ("plan goto-demo", False)
    assert flown.fields["start_state"] is None
    assert (replan.fields["label"], replan.fields["to"]) == ("re-plan to C", "C")
    assert replan.fields["replanned"] is True

    # The re-plan starts at the state measured when GOTO came: no step in the reference.
    start = _state12(replan.fields["start_state"])
    first = _state12(replan.fields["first_reference"])
    assert np.abs(first - start).max() < 1e-6, (first - start).tolist()
    # The gust had pushed the payload off the hold point at B farther than FOLLOW accepts a
    # re-plan's start to be from the payload (a plan from B would start with that step); the
    # re-plan was flown from within that bound. The hold swings the payload back toward B
    # (~0.15 m/s): a solve that took long (0.9 s beside two busy loops left 0.13 m of a
    # 0.26 m push) answers stale, and is asked for again from where the payload is then.
    plan = load_plan(PLAN)
    origin = np.array(flown.fields["origin_ned_m"], dtype=float)
    b_ned = np.array(plan.waypoints_ned_m["B"]) + origin
    (goto,) = [e for e in log.operator_commands if e.fields["command"].startswith("GOTO")]
    p = log.payload
    at_goto = p.state[int(np.searchsorted(p.utc_ns, goto.utc_ns)), 0:3]
    pushed_m = float(np.linalg.norm(at_goto - b_ned))
    gap_m = replan.fields["handover_gap_m"]
    solves = out.count("re-plan to C: ")
    print(
        f"GOTO C: payload {pushed_m:.3f} m off B at GOTO, {gap_m:.3f} m off the flown "
        f"re-plan's first reference at FOLLOW, after {solves} solve(s)"
    )
    assert gap_m <= STALE_POSITION_M < pushed_m, (gap_m, pushed_m)
    assert out.count("re-planning from here (solve ") == solves - 1, out
    # The re-plan is placed in the mission's frame where the loaded plan was: it ends on C.
    assert replan.fields["origin_ned_m"] == pytest.approx(flown.fields["origin_ned_m"])
    # The reference the controller flew at the handover tick is the re-plan's first state.
    k = int(np.searchsorted(p.utc_ns, replan.utc_ns))
    assert np.linalg.norm(p.reference[k, 0:3] - first[0:3]) < 0.02
    assert [e.fields["to_state"] for e in log.transitions] == [
        "TAKE_OFF",
        "HOVER",
        "FOLLOW_TRAJ",
        "HOVER",
        "FOLLOW_TRAJ",
        "HOVER",
        "LANDING",
        "GROUND",
    ]
    held_at_c = p.state[-1, 0:3]  # landed below C
    c_ned = np.array(plan.waypoints_ned_m["C"]) + origin
    assert np.linalg.norm(held_at_c[0:2] - c_ned[0:2]) < 0.3

    report_dir = tmp / "report"
    shown = subprocess.run(
        [sys.executable, "-m", "groundstation", "report", str(log_path), "--out", str(report_dir)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert shown.returncode == 0, shown.stdout + shown.stderr
    assert "Plans flown (one row per FOLLOW_TRAJ)" in shown.stdout
    table = shown.stdout.split("Plans flown (one row per FOLLOW_TRAJ)")[1]
    assert 0 < table.index("plan goto-demo") < table.index("re-plan to C"), table
    assert "re-plan to C" in (report_dir / "report.md").read_text()
    assert "re-plan to C" in (report_dir / "report.html").read_text()
    as_json = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "report",
            str(log_path),
            "--json",
            "--out",
            str(report_dir),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    plans = json.loads(as_json.stdout)["plans"]
    assert [p["segment"] for p in plans] == ["plan goto-demo", "re-plan to C"]
    assert plans[1]["duration_s"] == pytest.approx(replan.fields["duration_s"], abs=0.2)
    assert plans[1]["avg_tension_variance_n2"] >= 0.0
