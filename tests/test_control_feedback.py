"""The neighbouring-feedback controller: zero error, limits, origin offset, plan reproduction."""

import numpy as np
import pytest

from groundstation.control.factory import controller_for_plan
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan
from groundstation.sim.closed_loop import SimConfig, simulate
from groundstation.sim.disturbance import Gust


@pytest.fixture(scope="module")
def plan_tf5(missions_dir):
    return load_plan(missions_dir / "plans" / "paper-tf5.plan.json")


@pytest.fixture(scope="module")
def ldp(plan_tf5):
    return controller_for_plan(plan_tf5, "ldp")


def test_zero_error_gives_zero_feedback(plan_tf5, ldp):
    traj = plan_tf5.trajectory
    for t in np.linspace(0.0, traj.tf_s, 37):
        probe = ldp.command(float(t), traj.state(t))
        cmd = ldp.command(float(t), probe.x_ref.copy())
        assert np.array_equal(cmd.dx, np.zeros(12))
        assert np.array_equal(cmd.u, cmd.u_ref)
        np.testing.assert_allclose(cmd.u_ref, traj.input(t), atol=1e-12)
        np.testing.assert_allclose(cmd.x_ref, traj.state(t), atol=1e-5)
        np.testing.assert_allclose(cmd.u_rate, traj.input_rate(t), atol=1e-9)


def test_commands_stay_inside_the_limits(ldp):
    x = np.zeros(12)
    x[0:3] = [3.0, -3.0, 2.0]
    cmd = ldp.command(1.0, x)
    assert np.all(cmd.u >= ldp.limits.lower) and np.all(cmd.u <= ldp.limits.upper)
    assert cmd.saturated.any()
    assert np.all(cmd.u_rate[cmd.saturated] == 0.0)


def test_origin_offset_moves_the_reference_not_the_command(plan_tf5, ldp):
    origin = (10.0, -4.0, -1.5)
    shifted = ldp.with_origin(origin)
    x = plan_tf5.trajectory.state(2.0) + 0.01
    x_shifted = x.copy()
    x_shifted[0:3] += origin
    a, b = ldp.command(2.0, x), shifted.command(2.0, x_shifted)
    np.testing.assert_allclose(b.x_ref[0:3] - a.x_ref[0:3], origin)
    np.testing.assert_allclose(b.u, a.u, atol=1e-12)


def test_position_error_increases_tension_on_the_side_to_correct(ldp, plan_tf5):
    x = plan_tf5.trajectory.state(0.0).copy()
    x[2] += 0.05  # 5 cm below the reference (NED z down): all cables must pull harder
    cmd = ldp.command(0.0, x)
    assert np.all(cmd.tension_error_n > 0)
    assert cmd.position_error_m == pytest.approx(0.05)


@pytest.mark.parametrize("controller", ["ldp", "baseline"])
def test_disturbance_free_flight_reproduces_the_plan(plan_tf5, controller):
    model = model_for(plan_tf5.params)
    ctrl = controller_for_plan(plan_tf5, controller)
    traj = plan_tf5.trajectory if controller == "ldp" else plan_tf5.initial_guess
    config = SimConfig(gust=Gust(0.0), initial_pos_sigma_m=0.0)
    run = simulate(model, ctrl, traj, config, np.random.default_rng(0))
    ref = traj.state(run.t_s)
    # The collocation error: how far the plan's own u*(t), flown open loop, drifts from x*(t).
    open_loop = simulate(
        model, _OpenLoop(traj, ctrl.limits), traj, config, np.random.default_rng(0)
    )
    drift = np.abs(open_loop.x[:, 0:3] - ref[:, 0:3]).max()
    err = np.abs(run.x[:, 0:3] - ref[:, 0:3]).max()
    assert err <= max(drift, 1e-4) and err < 1e-3
    assert np.abs(run.u - traj.input(run.t_s)).max()[()] < 1e-2
    assert not run.saturated.any()


class _OpenLoop:
    """u = u*(t): the plan flown with no feedback."""

    def __init__(self, traj, limits):
        self.traj, self.limits = traj, limits
        self.t_end_s = traj.tf_s

    def reset(self):
        pass

    def command(self, t, x):
        from groundstation.control.command import Command

        u = self.traj.input(t)
        z = np.zeros_like(u)
        s = self.traj.state(t)
        rate = self.traj.state_rate(t)
        return Command(t, u, z, z, u, x, s, x - s, rate, rate, z, z.astype(bool))
