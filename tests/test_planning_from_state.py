"""Plans from a measured payload state: the first reference is the state, the end is a
waypoint at rest; STATE.json is validated like every other input; warm starts shifted from a
previous solution reach the same plan."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.planning.mission import load_mission
from groundstation.planning.planfile import PlanError, load_plan
from groundstation.planning.planner import (
    MIN_SEGMENT_S,
    Planner,
    mission_of_plan,
    segment_mission,
)
from groundstation.planning.state import PayloadState, StateError, load_state, parse_state
from groundstation.planning.warmstart import shifted

MISSION_WITH_C = """name = "abc"
start = "A"
[waypoints]
A = [0.0, 0.0, 0.0]
B = [1.5, 1.8, -0.9]
C = [-0.5, 1.0, -0.4]
[[segments]]
to = "B"
duration_s = 5.0
[[segments]]
to = "B"
duration_s = 0.5
[[segments]]
to = "A"
duration_s = 5.0
"""


@pytest.fixture(scope="module")
def mission_abc(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "abc.toml"
    path.write_text(MISSION_WITH_C)
    return load_mission(path)


@pytest.fixture(scope="module")
def hardware_plan(missions_dir):
    return load_plan(missions_dir / "plans" / "hardware.plan.json")


def measured(plan, t_s: float, seed: int = 0) -> PayloadState:
    """The plan's state at `t_s`, pushed off it (cm, mrad), with the plan's inputs."""
    rng = np.random.default_rng(seed)
    push = np.concatenate(
        [
            rng.normal(0, 0.03, 3),
            rng.normal(0, 0.01, 3),
            rng.normal(0, 0.05, 3),
            rng.normal(0, 0.02, 3),
        ]
    )
    return PayloadState.from_arrays(plan.trajectory.state(t_s) + push, plan.trajectory.input(t_s))


def test_plan_from_a_measured_state_starts_there_and_rests_at_a_new_waypoint(
    mission_abc, hardware_plan
):
    state = measured(hardware_plan, 2.0)
    segment = segment_mission(mission_abc, state, "C")
    outcome = Planner(segment).solve_from(segment, state)
    traj, plan = outcome.plan.trajectory, outcome.plan
    assert np.array_equal(traj.x[0], state.x_array)  # the first reference is the state
    assert np.array_equal(traj.u[0], state.u_array)  # and the cables' inputs: no step
    assert np.allclose(traj.x[-1, 0:3], [-0.5, 1.0, -0.4], atol=1e-9)
    assert np.allclose(traj.x[-1, 3:], 0.0, atol=1e-9)
    assert plan.start_state == state
    assert plan.segments[0].start == "measured" and plan.segments[0].to == "C"
    assert outcome.result.max_defect < 1e-6
    tensions = traj.u[:, 0::2]
    assert tensions.min() >= -1e-8 and tensions.max() <= plan.params.tension_max_n + 1e-8
    assert np.all(np.abs(traj.x[:, 3:5]) <= math.radians(plan.attitude_limit_deg) + 1e-8)
    # the default duration: the distance at the mission's mean speed (A-B in 5 s), ≥ 2 s
    distance = np.linalg.norm(np.array([-0.5, 1.0, -0.4]) - state.x_array[0:3])
    speed = np.linalg.norm([1.5, 1.8, -0.9]) / 5.0
    assert plan.duration_s == pytest.approx(max(MIN_SEGMENT_S, distance / speed), 1e-9)


def test_shifted_warm_start_reaches_the_cold_plan(mission_abc, hardware_plan):
    first = measured(hardware_plan, 1.0, seed=1)
    seg1 = segment_mission(mission_abc, first, "B", duration_s=4.0)
    planner = Planner(seg1)
    previous = planner.solve_from(seg1, first).result
    # 0.1 s later along the new plan, pushed a little further
    later = PayloadState.from_arrays(
        previous.trajectory.state(0.1) + 0.005, previous.trajectory.input(0.1)
    )
    seg2 = segment_mission(mission_abc, later, "B", duration_s=3.9)
    warm = shifted(previous, 0.1, seg2)
    assert warm is not None and np.allclose(warm.trajectory.x[-1], previous.trajectory.x[-1])
    cold = planner.solve_from(seg2, later)
    hot = planner.solve_from(seg2, later, warm)
    assert hot.result.success and np.array_equal(hot.plan.trajectory.x[0], later.x_array)
    # equal tensions are optimal along a family of paths: the same optimum, not the same path
    assert hot.result.cost_n2 <= 1e-8 and cold.result.cost_n2 <= 1e-8
    assert hot.result.max_defect < 1e-6
    assert np.allclose(hot.plan.trajectory.x[-1], cold.plan.trajectory.x[-1], atol=1e-9)
    assert hot.result.iterations <= cold.result.iterations
    assert shifted(previous, 4.0, seg2) is None  # nothing left of a plan that has ended


def write_state(path, state: PayloadState, **changes):
    doc = state.to_dict() | changes
    path.write_text(json.dumps(doc))
    return path


def test_cli_plans_from_state_to_a_waypoint(tmp_path, capsys, mission_abc, hardware_plan):
    state = measured(hardware_plan, 6.0, seed=2)  # in the hold at B
    state_file = write_state(tmp_path / "state.json", state)
    out = tmp_path / "abc-to-C.plan.json"
    args = ["plan", mission_abc.source, "--from-state", str(state_file), "--to", "C"]
    assert main([*args, "--duration", "3.0", "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "Solve_Succeeded" and report["duration_s"] == pytest.approx(3.0)
    plan = load_plan(out)
    assert plan.start_state == state and plan.mission_name == "abc-to-C"
    assert np.array_equal(plan.trajectory.x[0], state.x_array)
    assert load_state(state_file, mission_abc) == state
    # a plan whose start_state is not its first node is refused, naming the field
    doc = json.loads(out.read_text())
    doc["start_state"]["vel_ned_mps"][0] += 0.1
    edited = tmp_path / "edited.plan.json"
    edited.write_text(json.dumps(doc))
    with pytest.raises(PlanError, match=r"edited\.plan\.json: field start_state: differs"):
        load_plan(edited)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (
            {"tension_n": [1.9, 1.9, 5.0, 1.9]},
            "field tension_n[2]: 5.0: allowed a number in [0, 4.5]",
        ),
        (
            {"euler_rad": [0.3, 0.0, 0.0]},
            "field euler_rad[0]: 0.3: allowed a number in [-0.174533, 0.174533]",
        ),
        (
            {"beta_rad": [0.0, 0.6, 2.5, -2.5]},
            "field beta_rad[0]: 0.0: allowed a number in [-0.876155, -0.352557] (sector of "
            "cable 1)",
        ),
        (
            {"vel_ned_mps": [0.0, 0.0]},
            "field vel_ned_mps: [0.0, 0.0]: expected a list of 3 numbers",
        ),
        (
            {"rate_body_radps": [0.0, "fast", 0.0]},
            "field rate_body_radps[1]: 'fast': allowed a number",
        ),
        ({"pos_ned_m": [0.0, float("nan"), 0.0]}, "field pos_ned_m[1]: nan"),
        ({"colour": "red"}, "unknown field(s) ['colour']"),
        ({"schema": "groundstation.plan"}, "field schema: 'groundstation.plan', expected"),
        ({"version": 7}, "field version: 7"),
    ],
)
def test_bad_state_exits_2_naming_file_field_and_range(
    tmp_path, capsys, mission_abc, hardware_plan, change, expected
):
    state_file = write_state(tmp_path / "bad.json", measured(hardware_plan, 6.0), **change)
    out = tmp_path / "p.plan.json"
    assert main(["plan", mission_abc.source, "--from-state", str(state_file), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(state_file) in err and expected in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--to", "C"], "--to needs --from-state"),
        (["--from-state", "STATE", "--duration", "0"], "--duration 0: allowed (0, 600] s"),
        (["--from-state", "STATE", "--min-time"], "--min-time does not go with --from-state"),
        (["--from-state", "STATE", "--to", "D"], "waypoint 'D' is not in the mission"),
        (["--from-state", "missing.json"], "missing.json: no such state file"),
    ],
)
def test_bad_flags_exit_2(tmp_path, capsys, mission_abc, hardware_plan, flags, expected):
    state_file = write_state(tmp_path / "s.json", measured(hardware_plan, 6.0))
    flags = [
        str(state_file) if f == "STATE" else str(tmp_path / f) if f.endswith(".json") else f
        for f in flags
    ]
    out = tmp_path / "p.plan.json"
    assert main(["plan", mission_abc.source, *flags, "-o", str(out)]) == 2
    assert expected in capsys.readouterr().err
    assert not out.exists()


def test_unreadable_state_files_are_named(tmp_path, mission_abc):
    broken = tmp_path / "broken.json"
    broken.write_text('{"schema": ')
    with pytest.raises(StateError, match=r"broken\.json: not a valid state file"):
        load_state(broken, mission_abc)
    with pytest.raises(StateError, match=r"is a directory|cannot read"):
        load_state(tmp_path, mission_abc)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=12), inner, max_size=5)
    ),
    max_leaves=20,
)


@settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    doc=st.one_of(
        _json,
        st.fixed_dictionaries(
            {"schema": st.just("groundstation.payload_state"), "version": st.just(1)},
            optional={
                k: st.lists(st.floats(-10, 10) | st.integers(-5, 5) | _json, max_size=5)
                for k in (
                    "pos_ned_m",
                    "euler_rad",
                    "vel_ned_mps",
                    "rate_body_radps",
                    "tension_n",
                    "beta_rad",
                )
            },
        ),
    )
)
def test_any_document_is_a_state_within_limits_or_an_error_naming_the_file(mission_abc, doc):
    try:
        state = parse_state(doc, "gen.json", mission_abc)
    except StateError as exc:
        assert str(exc).startswith("gen.json: ")
        return
    x, u = state.x_array, state.u_array
    assert x.shape == (12,) and u.shape == (8,) and np.all(np.isfinite(x))
    lo, hi = mission_abc.params.sector_bounds_rad()
    assert np.all((lo <= u[1::2]) & (u[1::2] <= hi))
    assert np.all(np.abs(x[3:5]) <= math.radians(mission_abc.attitude_limit_deg))


@pytest.mark.parametrize("name", ["hardware", "goto-demo", "paper-tf5"])
def test_a_plan_tells_the_mission_it_was_solved_for(name):
    """What a re-plan in the air plans with: the mission read back out of its plan file."""
    missions = Path(__file__).resolve().parents[1] / "missions"
    mission = load_mission(missions / f"{name}.toml")
    told = mission_of_plan(load_plan(missions / "plans" / f"{name}.plan.json"), "the plan")
    assert told.segments == mission.segments
    assert told.waypoints_ned_m == mission.waypoints_ned_m and told.start == mission.start
    assert told.params == mission.params
    assert (told.tension_min_n, told.attitude_limit_deg) == (
        mission.tension_min_n,
        mission.attitude_limit_deg,
    )
