"""Gusts, drag and the closed-loop simulation (few seeds; the 20-seed figures come from the CLI)."""

import json

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.control.factory import controller_for_plan
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan
from groundstation.sim.closed_loop import SimConfig, simulate
from groundstation.sim.disturbance import Drag, Gust
from groundstation.sim.metrics import run_metrics


def test_drag_opposes_the_airspeed_with_the_stated_coefficients():
    drag = Drag(area_m2=0.1, drag_coefficient=1.0)
    v, w = np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    np.testing.assert_allclose(drag.force_ned(v, w), [-0.5 * 1.225 * 4.0 * 0.1, 0.0, 0.0])
    assert np.all(drag.force_ned(v, v) == 0)


def test_gust_is_redrawn_every_step_or_held():
    rng = np.random.default_rng(1)
    white = Gust(2.5).sequence(20000, 0.005, rng)
    assert white.shape == (20000, 3)
    assert np.std(white) == pytest.approx(2.5, rel=0.03)
    assert np.all(np.diff(white[:50], axis=0) != 0)
    held = Gust(2.5, hold_s=0.1).sequence(100, 0.005, rng)
    blocks = held.reshape(5, 20, 3)
    assert np.all(blocks == blocks[:, :1])
    assert np.all(blocks[1:, 0] != blocks[:-1, 0])


def test_bad_sim_settings_are_refused():
    with pytest.raises(ValueError, match="≥ 200"):
        SimConfig(rate_hz=100)
    with pytest.raises(ValueError, match="divide"):
        SimConfig(rate_hz=200, control_hz=70)
    with pytest.raises(ValueError, match="gust hold"):
        Gust(2.5, hold_s=0.0)


def test_gust_flight_keeps_the_optimal_plan_well_below_the_initial_guess(missions_dir):
    plan = load_plan(missions_dir / "plans" / "paper-tf5.plan.json")
    model = model_for(plan.params)
    costs = {}
    for ref, traj in (("optimal", plan.trajectory), ("initial", plan.initial_guess)):
        ctrl = controller_for_plan(plan, "ldp", ref)
        runs = [
            run_metrics(simulate(model, ctrl, traj, SimConfig(), np.random.default_rng(s)))
            for s in range(2)
        ]
        costs[ref] = np.mean([r.tracked_cost_n2 for r in runs])
        if ref == "optimal":
            assert all(r.saturated_steps == 0 for r in runs)
            assert max(r.max_tension_error_n for r in runs) < 2 * 0.0596
    assert costs["optimal"] < 0.0075
    assert costs["initial"] > 30 * costs["optimal"]


def test_control_rate_below_the_integration_rate_holds_the_input(missions_dir):
    plan = load_plan(missions_dir / "plans" / "paper-tf2.8.plan.json")
    model = model_for(plan.params)
    ctrl = controller_for_plan(plan, "ldp")
    config = SimConfig(rate_hz=200, control_hz=50)
    run = simulate(model, ctrl, plan.trajectory, config, np.random.default_rng(3))
    assert np.all(run.u[1:4] == run.u[0]) and np.any(run.u[4] != run.u[0])
    assert run_metrics(run).max_position_error_m < 0.5


def test_sim_command_prints_json_and_writes_plots(missions_dir, tmp_path, capsys):
    plan = str(missions_dir / "plans" / "paper-tf5.plan.json")
    args = ["--seeds", "2", "--compare", "--gust-hold", "0.1", "--out", str(tmp_path), "--json"]
    code = main(["sim", plan, *args])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("max_tension_error_n", "tracked_cost_n2"):
        assert set(report[key]) == {"mean", "std"}
    assert report["reference"] == "optimal" and report["comparison"]["reference"] == "initial"
    assert report["cost_ratio_initial_over_optimal"] > 1
    assert len(report["per_seed"]) == 2 and report["gust_hold_s"] == 0.1
    assert len(list(tmp_path.glob("*.png"))) == 4


def test_sim_command_table_and_bad_plan(missions_dir, tmp_path, capsys):
    plan = str(missions_dir / "plans" / "paper-tf2.8.plan.json")
    assert main(["sim", plan, "--controller", "baseline", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert "initial" in out and "max |δT|" in out
    assert main(["sim", str(tmp_path / "missing.plan.json")]) == 2
    assert "no such plan file" in capsys.readouterr().err
