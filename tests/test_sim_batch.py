"""The vectorised simulation: a batch of seeds equals each seed flown alone, to round-off."""

import numpy as np
import pytest

from groundstation.control.factory import controller_for_plan, reference_of
from groundstation.model import model_for
from groundstation.planning.allocation import AllocationLimits, CableAllocator
from groundstation.planning.planfile import load_plan
from groundstation.sim.closed_loop import SimConfig, simulate, simulate_batch
from groundstation.sim.disturbance import Gust
from groundstation.sim.metrics import batch_metrics, run_metrics

ROUND_OFF = dict(rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def plan(missions_dir):
    return load_plan(missions_dir / "plans" / "paper-tf2.8.plan.json")


@pytest.mark.parametrize(
    ("kind", "config"),
    [
        ("ldp", SimConfig(gust=Gust(2.5))),
        ("baseline", SimConfig(gust=Gust(4.0, hold_s=0.2), control_hz=50)),
    ],
)
def test_a_batch_of_seeds_equals_each_seed_flown_alone(plan, kind, config):
    model = model_for(plan.params)
    ctrl = controller_for_plan(plan, kind)
    traj = reference_of(plan, "optimal" if kind == "ldp" else "initial")
    seeds = [3, 11, 12, 40]
    alone = [simulate(model, ctrl, traj, config, np.random.default_rng(s)) for s in seeds]
    batch = simulate_batch(model, ctrl, traj, config, [np.random.default_rng(s) for s in seeds])
    assert batch.x.shape == (len(seeds), *alone[0].x.shape)
    np.testing.assert_array_equal(batch.t_s, alone[0].t_s)
    for i, run in enumerate(alone):
        one = batch.flight(i)
        np.testing.assert_array_equal(one.wind_ned_mps, run.wind_ned_mps)
        np.testing.assert_allclose(one.x, run.x, **ROUND_OFF)
        np.testing.assert_allclose(one.u, run.u, **ROUND_OFF)
        np.testing.assert_array_equal(one.x_ref, run.x_ref)
        np.testing.assert_array_equal(one.saturated, run.saturated)
    # The seeds differ from each other (no seed's draws leak into another's flight).
    assert len({float(batch.x[i, -1, 0]) for i in range(len(seeds))}) == len(seeds)
    figures = batch_metrics(batch)
    for got, want in zip(figures, (run_metrics(r) for r in alone), strict=True):
        assert got.saturated_steps == want.saturated_steps and not got.diverged
        for field in ("max_tension_error_n", "tracked_cost_n2", "max_position_error_m"):
            assert getattr(got, field) == pytest.approx(getattr(want, field), rel=1e-9)
    if kind == "baseline":
        assert any(f.saturated_steps > 0 for f in figures)  # the bounded allocation ran too


def test_batched_allocation_equals_one_wrench_at_a_time(plan):
    params = plan.params
    model = model_for(params)
    lo, hi = params.sector_bounds_rad()
    limits = AllocationLimits(plan.tension_min_n, params.tension_max_n, lo, hi)
    alloc = CableAllocator(model, limits)
    hover, _ = model.wrench_and_jacobian(params.hover_input())
    rng = np.random.default_rng(7)
    # Small demands (exact least-norm steps) and large ones (bounded steps), mixed in one batch.
    wrenches = hover + rng.normal(0.0, 1.0, (24, 6)) * np.repeat([0.05, 3.0], 12)[:, None]
    starts = params.hover_input() + rng.normal(0.0, 0.05, (24, params.input_size))
    batch = alloc.allocate(wrenches, starts)
    assert batch.saturated[:12].sum() == 0 and batch.saturated[12:].any(axis=1).all()
    for i in range(len(wrenches)):
        one = alloc.allocate(wrenches[i], starts[i])
        np.testing.assert_allclose(batch.u[i], one.u, **ROUND_OFF)
        assert batch.residual[i] == pytest.approx(one.residual, abs=1e-12)


def test_a_flight_whose_state_blows_up_is_marked_and_held_finite(plan):
    model = model_for(plan.params)
    ctrl = controller_for_plan(plan, "ldp")
    violent = SimConfig(gust=Gust(1e6))
    rngs = [np.random.default_rng(s) for s in (0, 1)]
    batch = simulate_batch(model, ctrl, plan.trajectory, violent, rngs)
    assert batch.diverged.tolist() == [True, True]
    assert np.all(np.isfinite(batch.x))
    assert all(f.diverged for f in batch_metrics(batch))
    calm = simulate(model, ctrl, plan.trajectory, SimConfig(gust=Gust(0.0)), rngs[0])
    assert not run_metrics(calm).diverged
