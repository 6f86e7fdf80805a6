"""The planner: the paper's cases, plan files, allocation, bad input, the CLI."""

import json
import math

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.model import PayloadParams, model_for
from groundstation.planning.allocation import AllocationLimits, CableAllocator
from groundstation.planning.mission import MissionError, load_mission
from groundstation.planning.planfile import PlanError, load_plan, save_plan
from groundstation.planning.planner import Planner

from .test_model import ring_attachments_params


@pytest.mark.parametrize("tf", [5.0, 2.8, 2.3])
def test_paper_cases_reach_equal_tensions(solved_paper_plans, tf):
    outcome = solved_paper_plans[tf]
    plan, s = outcome.plan, outcome.plan.summary
    assert plan.solver["success"]
    assert plan.solver["cost_n2"] <= 1e-8  # Table 4: 2.4e-9 and 2.7e-9 N²
    assert outcome.initial_cost_n2 > 1e3 * max(plan.solver["cost_n2"], 1e-12)
    assert s["min_sigma_ratio"] > 0
    assert s["max_tilt_deg"] <= plan.attitude_limit_deg + 0.5  # limit holds at the nodes
    assert np.all(np.abs(plan.trajectory.x[:, 3:5]) <= math.radians(10.0) + 1e-6)
    tensions = plan.trajectory.u[:, 0::2]
    assert 0.0 - 1e-6 <= s["tension_min_n"] == pytest.approx(tensions.min())
    assert tensions.max() <= plan.params.tension_max_n + 1e-6
    assert np.allclose(plan.trajectory.x[-1, 0:3], [1.5, 1.8, -0.9], atol=1e-9)
    assert np.allclose(plan.trajectory.x[-1, 3:], 0.0, atol=1e-9)


def test_shorter_missions_need_higher_tension_swings(solved_paper_plans):
    spans = [
        solved_paper_plans[tf].plan.summary["tension_max_n"]
        - solved_paper_plans[tf].plan.summary["tension_min_n"]
        for tf in (5.0, 2.8, 2.3)
    ]
    assert spans[0] < spans[1] < spans[2]


def test_plan_round_trip_and_evaluation_between_nodes(solved_paper_plans, tmp_path):
    plan = solved_paper_plans[5.0].plan
    path = tmp_path / "p.plan.json"
    save_plan(plan, path)
    loaded = load_plan(path, expected=PayloadParams())
    assert loaded.model_hash == plan.model_hash
    assert np.array_equal(loaded.trajectory.x, plan.trajectory.x)
    traj = loaded.trajectory
    model = model_for(loaded.params)
    assert np.allclose(traj.state(traj.t_s), traj.x)
    # midpoints: the Hermite value of the collocation and a vanishing defect
    t_mid = 0.5 * (traj.t_s[:-1] + traj.t_s[1:])
    h = np.diff(traj.t_s)[:, None]
    hermite_mid = 0.5 * (traj.x[:-1] + traj.x[1:]) + h / 8 * (traj.xdot[:-1] - traj.xdot[1:])
    assert np.allclose(traj.state(t_mid), hermite_mid, atol=1e-12)
    assert np.allclose(traj.input(t_mid), 0.5 * (traj.u[:-1] + traj.u[1:]))
    defects = [traj.state_rate(t) - model.rhs(traj.state(t), traj.input(t)) for t in t_mid]
    assert np.max(np.abs(defects)) < 1e-6


def test_plan_refused_when_corrupt_or_mismatched(solved_paper_plans, tmp_path):
    plan = solved_paper_plans[5.0].plan
    good = tmp_path / "good.plan.json"
    save_plan(plan, good)
    with pytest.raises(PlanError, match="mass_kg"):
        load_plan(good, expected=PayloadParams(mass_kg=1.2))
    doc = json.loads(good.read_text())
    doc["model"]["params"]["mass_kg"] = 0.9
    altered = tmp_path / "altered.plan.json"
    altered.write_text(json.dumps(doc))
    with pytest.raises(PlanError, match=r"model.hash"):
        load_plan(altered)
    doc = json.loads(good.read_text())
    doc["trajectory"]["u"] = [row[:6] for row in doc["trajectory"]["u"]]
    short = tmp_path / "short.plan.json"
    short.write_text(json.dumps(doc))
    with pytest.raises(PlanError, match="inputs 8"):
        load_plan(short)
    truncated = tmp_path / "trunc.plan.json"
    truncated.write_text(good.read_text()[:500])
    with pytest.raises(PlanError, match=r"trunc\.plan\.json: not a valid plan file"):
        load_plan(truncated)
    with pytest.raises(PlanError, match="no such plan file"):
        load_plan(tmp_path / "missing.plan.json")


def test_allocation_meets_the_wrench_exactly_when_no_bound_is_active():
    params = PayloadParams()
    model = model_for(params)
    lo, hi = params.sector_bounds_rad()
    allocator = CableAllocator(model, AllocationLimits(0.0, params.tension_max_n, lo, hi))
    rng = np.random.default_rng(7)
    weight = np.array([0, 0, -params.mass_kg * 9.81, 0, 0, 0])
    for _ in range(20):
        wrench = weight + np.concatenate([rng.normal(0, 0.5, 3), rng.normal(0, 0.02, 3)])
        result = allocator.allocate(wrench)
        assert not result.saturated.any()
        achieved = np.asarray(model.wrench(result.u)[0]).ravel()
        assert np.allclose(achieved, wrench, atol=1e-9)
    beyond = allocator.allocate(weight * 3)  # needs more than Tmax on every cable
    assert beyond.saturated[0::2].all() and beyond.residual > 1.0


def write_mission(path, body: str):
    path.write_text(
        'name = "t"\nstart = "A"\n[waypoints]\nA = [0.0, 0.0, 0.0]\nB = [1.5, 1.8, -0.9]\n' + body
    )
    return path


@pytest.mark.parametrize("n", [3, 6])
def test_three_and_six_cable_payloads_plan(tmp_path, n):
    params = ring_attachments_params(n)
    rows = ", ".join(f"[{g[0]!r}, {g[1]!r}, {g[2]!r}]" for g in params.attachments_body_m)
    centers = ", ".join(repr(c) for c in params.sector_center_deg)
    mission = write_mission(
        tmp_path / f"n{n}.toml",
        '[[segments]]\nto = "B"\nduration_s = 5.0\n'
        f"[model]\nattachments_body_m = [{rows}]\nsector_center_deg = [{centers}]\n",
    )
    outcome = Planner(load_mission(mission)).solve()
    assert outcome.plan.params.n_cables == n
    assert outcome.plan.trajectory.u.shape[1] == 2 * n
    assert outcome.plan.solver["cost_n2"] <= 1e-8
    assert outcome.plan.summary["min_sigma_ratio"] > 0


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("", "field segments: missing"),
        (
            '[[segments]]\nto = "B"\n',
            "field segments[0].duration_s: missing; required, a number in (0, 600]",
        ),
        ('[[segments]]\nto = "B"\nduraton_s = 5.0\n', "field segments[0].duraton_s: unknown"),
        (
            '[[segments]]\nto = "C"\nduration_s = 5.0\n',
            "field segments[0].to: 'C' is not a waypoint; allowed ['A', 'B']",
        ),
        (
            '[[segments]]\nto = "B"\nduration_s = 5.0\n[limits]\nattitude_limit_deg = 60\n',
            "field limits.attitude_limit_deg: 60 is out of range; allowed (0, 45]",
        ),
        (
            '[[segments]]\nto = "B"\nduration_s = 5.0\n[limits]\ntension_max_n = -2\n',
            "tension_max_n = -2",
        ),
        (
            '[[segments]]\nto = "B"\nduration_s = 5.0\n[collocation]\npoints = 1\n',
            "field collocation.points: 1: allowed an integer in [3, 401]",
        ),
    ],
)
def test_bad_mission_names_file_field_and_range(tmp_path, body, expected):
    path = write_mission(tmp_path / "bad.toml", body)
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(path) in str(err.value)
    assert expected in str(err.value)


def test_cli_plan_json_and_warm_start(missions_dir, tmp_path, capsys):
    out = tmp_path / "tf5.plan.json"
    assert main(["plan", str(missions_dir / "paper-tf5.toml"), "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in (
        "status",
        "initial_cost_n2",
        "optimal_cost_n2",
        "solve_time_s",
        "iterations",
        "max_tilt_deg",
        "tension_min_n",
        "tension_max_n",
        "sector_bound_active",
        "min_sigma_ratio",
    ):
        assert key in report
    assert report["status"] == "Solve_Succeeded" and report["optimal_cost_n2"] <= 1e-8
    assert load_plan(out).mission_name == "paper-tf5"
    warm_out = tmp_path / "warm.plan.json"
    args = ["plan", str(missions_dir / "paper-tf5.toml"), "-o", str(warm_out), "--warm", str(out)]
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "optimal cost" in table and "min σ6/σ1 of E" in table
    assert load_plan(warm_out).solver["cost_n2"] <= 1e-8


def test_infeasible_mission_exits_nonzero_and_writes_no_plan(tmp_path, capsys):
    mission = write_mission(tmp_path / "fast.toml", '[[segments]]\nto = "B"\nduration_s = 1.0\n')
    out = tmp_path / "fast.plan.json"
    assert main(["plan", str(mission), "-o", str(out), "--json"]) == 1
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["status"] != "Solve_Succeeded"
    assert report["binding"]  # the constraints at their limit are named
    assert "no plan written" in captured.err
    assert not out.exists()
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.wall_s(15)
def test_min_time_names_the_first_binding_bound(missions_dir, tmp_path, capsys):
    out = tmp_path / "min.plan.json"
    args = ["plan", str(missions_dir / "paper-tf5.toml"), "--min-time", "--json", "-o", str(out)]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert 1.0 < report["min_time_s"] < report["first_binding_time_s"] < 2.8
    assert report["binding"] and all("[" in b or "attitude" in b for b in report["binding"])
    plan = load_plan(out)
    assert plan.duration_s == pytest.approx(report["min_time_s"])
    # a little faster than the minimum is infeasible
    faster = write_mission(
        tmp_path / "faster.toml",
        f'[[segments]]\nto = "B"\nduration_s = {report["min_time_s"] * 0.97}\n',
    )
    assert main(["plan", str(faster), "-o", str(tmp_path / "x.json")]) == 1


def test_missing_or_malformed_mission_file_is_named(tmp_path):
    with pytest.raises(MissionError, match=r"nope\.toml: no such mission file"):
        load_mission(tmp_path / "nope.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text('name = "x\n')
    with pytest.raises(MissionError, match=r"broken\.toml: not valid TOML"):
        load_mission(broken)
