"""GOTO in simulated time: A → B, a gust in the hold at B, GOTO C re-planned from the pushed
state (C in no segment of the plan), flown, landed, on the mock's world with the re-planner
solving inline; its log and the report of it (each plan flown a row). A GOTO while a stronger
gust swings the payload: each answer comes stale and is asked for again up to MAX_SOLVES,
FOLLOW refuses the last; once the payload is calm a GOTO again is flown. The first flight
twice gives the same records and log messages.

Determinism: a solve holds the virtual time still, so it takes no simulated time; the
summary's solve time is the flight clock's (0 ms), its answer time one tick (20 ms). Both
repeat; what the two flights differ in is the log-space preflight check only (the disk's
directory and free bytes, as in `tests/test_simtime_determinism.py`).
"""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from groundstation.cli import main as groundstation_main
from groundstation.flightlog import read_flight
from groundstation.flightlog.schemas import PAYLOAD_STATE_FIELDS
from groundstation.mission.config import RunnerConfig
from groundstation.mission.goto import MAX_SOLVES, STALE_POSITION_M, STALE_SPEED_MPS
from groundstation.mission.machine import State
from groundstation.planning.planfile import load_plan
from tests.simtime_support import ROOT, events, fly_recorded, ticks, transitions
from tests.test_simtime_determinism import _messages, _without_log_space

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

PLAN = ROOT / "missions" / "plans" / "goto-demo.plan.json"
REPLAN = RunnerConfig(replan=True)
# The gust starts 1.5 s into the hold at B (the plan lasts 5.5 s) and blows east for 12 s:
# through the re-plan and the flight to C, a steady push the re-plan starts from.
GUST = "gust:value=2.5,dir=90,at=FOLLOW_TRAJ+7,duration=12"
SCRIPT = """\
TAKE_OFF
wait HOVER
wait replanner 120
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
# 4 m/s east from 1.5 s into the hold at B: the payload swings east faster than FOLLOW takes
# a re-plan's start (0.3 m/s) from about 1.8 s to 2.7 s into the hold, peaking at 0.43 m/s.
STRONG_GUST = "gust:value=4,dir=90,at=FOLLOW_TRAJ+7,duration=12"
SWINGING_SCRIPT = """\
TAKE_OFF
wait HOVER
wait replanner 120
FOLLOW
wait FOLLOW_TRAJ
wait HOVER      # at B
sleep 2.2       # the gust swings the payload east at 0.4 m/s
goto C
wait replan 20  # three answers, each stale: the last one kept, stale
FOLLOW          # refused: the re-plan is dropped
sleep 3         # the payload has come to rest in the gust
goto C
wait replan 20
FOLLOW
wait FOLLOW_TRAJ
wait HOVER      # at C
LAND
wait GROUND
"""


def _fly_goto(log_dir, script: str = SCRIPT, gust: str = GUST):
    return fly_recorded(log_dir, script, PLAN, REPLAN, faults=[gust])


def _state12(obj: dict) -> np.ndarray:
    return np.array([v for f in PAYLOAD_STATE_FIELDS for v in obj[f]], dtype=float)


@pytest.fixture(scope="module")
def goto_flights(tmp_path_factory):
    return [_fly_goto(tmp_path_factory.mktemp(f"goto{k}")) for k in range(2)]


@pytest.fixture(scope="module")
def swinging_flight(tmp_path_factory):
    return _fly_goto(tmp_path_factory.mktemp("swinging"), SWINGING_SCRIPT, STRONG_GUST)


def _texts(records) -> list[str]:
    return [e.text for e in events(records)]


def test_a_re_plan_to_c_from_the_gust_pushed_state_is_flown_and_logged(goto_flights):
    flight, log_path = goto_flights[0]
    texts = _texts(flight.records)
    assert flight.result.ok and flight.result.reason == "landed", flight.result
    assert "re-planner ready: GOTO to A, B, C" in texts
    assert "GOTO from script: stay (re-planning from here): to C" in texts
    (answered,) = [t for t in texts if t.startswith("re-plan to C: ")]
    # on the flight's clock: the solve took no simulated time, the answer came a tick later
    assert "solved in 0 ms" in answered and answered.endswith("answered in 20 ms; FOLLOW flies it")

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
    # The gust had pushed the payload off B farther than FOLLOW accepts a re-plan's start to
    # be from the payload; the re-plan, answered a tick after GOTO, was flown within it.
    plan = load_plan(PLAN)
    origin = np.array(flown.fields["origin_ned_m"], dtype=float)
    b_ned = np.array(plan.waypoints_ned_m["B"]) + origin
    (goto,) = [e for e in log.operator_commands if e.fields["command"].startswith("GOTO")]
    p = log.payload
    at_goto = p.state[int(np.searchsorted(p.utc_ns, goto.utc_ns)), 0:3]
    pushed_m = float(np.linalg.norm(at_goto - b_ned))
    gap_m = replan.fields["handover_gap_m"]
    assert gap_m <= STALE_POSITION_M < pushed_m, (gap_m, pushed_m)
    assert not [t for t in texts if "re-planning from here (solve " in t]  # one solve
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


def test_the_report_has_a_row_for_each_plan_flown(goto_flights, tmp_path, capsys):
    """`groundstation report` of the GOTO flight's log: the loaded plan, then the re-plan,
    in its table, its markdown, its HTML and its JSON."""
    _, log_path = goto_flights[0]
    replan = read_flight(log_path).plans[1]
    report_dir = tmp_path / "report"
    assert groundstation_main(["report", str(log_path), "--out", str(report_dir)]) == 0
    shown = capsys.readouterr().out
    assert "Plans flown (one row per FOLLOW_TRAJ)" in shown, shown
    table = shown.split("Plans flown (one row per FOLLOW_TRAJ)")[1]
    assert 0 < table.index("plan goto-demo") < table.index("re-plan to C"), table
    assert "re-plan to C" in (report_dir / "report.md").read_text()
    assert "re-plan to C" in (report_dir / "report.html").read_text()
    args = ["report", str(log_path), "--json", "--out", str(report_dir)]
    assert groundstation_main(args) == 0
    plans = json.loads(capsys.readouterr().out)["plans"]
    assert [p["segment"] for p in plans] == ["plan goto-demo", "re-plan to C"]
    assert plans[1]["duration_s"] == pytest.approx(replan.fields["duration_s"], abs=0.2)
    assert plans[1]["avg_tension_variance_n2"] >= 0.0


def test_follow_flies_the_re_plan_to_its_end_at_c(goto_flights):
    flight, _ = goto_flights[0]
    follows = [r for r in events(flight.records) if r.plan is not None]
    assert [f.plan.label for f in follows] == ["plan goto-demo", "re-plan to C"]
    replan = follows[1].plan
    second = [
        t for t in ticks(flight.records, State.FOLLOW_TRAJ) if t.scheduled_s >= follows[1].t_mono_s
    ]
    assert second[-1].plan_time_s >= replan.duration_s - 0.02  # flown to its end
    errors = np.array([t.command.position_error_m for t in second])
    assert errors.max() <= 0.4, errors.max()
    c_ned = np.array(replan.origin_ned_m) + np.array(load_plan(PLAN).waypoints_ned_m["C"])
    assert np.linalg.norm(second[-1].snapshot.payload.pos_ned_m - c_ned) < 0.3  # at C


def test_answers_stale_while_the_payload_swings_are_asked_for_again(swinging_flight):
    flight, _ = swinging_flight
    texts = _texts(flight.records)
    assert flight.result.ok and flight.result.reason == "landed", flight.result
    answers = [t for t in texts if t.startswith("re-plan to C: ")]
    # the first GOTO: MAX_SOLVES answers, each stale (the payload faster than FOLLOW takes)
    assert len(answers) == MAX_SOLVES + 1
    for solve, text in enumerate(answers[:MAX_SOLVES], start=1):
        assert "; stale already: the payload is " in text, text
        speed_mps = float(text.split(" m/s (allowed")[0].rsplit(" ", 1)[1])
        assert speed_mps > STALE_SPEED_MPS, text
        if solve < MAX_SOLVES:
            assert text.endswith(f"re-planning from here (solve {solve + 1} of {MAX_SOLVES})")
        else:
            assert text.endswith(f"(allowed {STALE_POSITION_M:g} m, {STALE_SPEED_MPS:g} m/s)")
    # FOLLOW refuses the last one, dropping it; the GOTO again, the payload calm, is flown
    refused = [t for t in texts if t.startswith("FOLLOW from script: refuse (")]
    assert len(refused) == 1, texts
    assert refused[0].startswith(
        "FOLLOW from script: refuse (re-plan to C dropped: the payload is "
    )
    assert refused[0].endswith("; GOTO again)")
    assert answers[-1].endswith("; FOLLOW flies it")
    follows = [r.plan for r in events(flight.records) if r.plan is not None]
    assert [f.label for f in follows] == ["plan goto-demo", "re-plan to C"]
    assert follows[1].handover_gap_m <= STALE_POSITION_M
    assert transitions(flight.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]


def test_the_same_goto_flight_publishes_the_same_records_and_log_messages(goto_flights):
    (a, path_a), (b, path_b) = goto_flights
    assert len(a.records) == len(b.records) > 1000
    differing = [
        k
        for k, (x, y) in enumerate(zip(a.records, b.records, strict=True))
        if pickle.dumps(x) != pickle.dumps(y)
    ]
    assert len(differing) == 1  # the log-space check, and nothing else: the re-plan repeats
    x, y = a.records[differing[0]], b.records[differing[0]]
    assert x.text.startswith("log space:")
    assert _without_log_space(x.text) == _without_log_space(y.text)
    assert a.truth == b.truth and a.sim_s == b.sim_s
    ma, mb = _messages(path_a), _messages(path_b)
    assert len(ma) == len(mb) > 10_000
    differing = [(x, y) for x, y in zip(ma, mb, strict=True) if x != y]
    assert sorted(x[0] for x, _ in differing) == ["/log", "/preflight"]
    for x, y in differing:
        assert x[:4] == y[:4]
        assert _without_log_space(x[4].decode()) == _without_log_space(y[4].decode())
