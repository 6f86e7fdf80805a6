"""The baseline controller: exact wrench allocation, zero error, limits."""

import numpy as np
import pytest

from groundstation.control.baseline import BaselineController, desired_wrench_body
from groundstation.control.factory import controller_for_plan
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan


@pytest.fixture(scope="module")
def plan_tf5(missions_dir):
    return load_plan(missions_dir / "plans" / "paper-tf5.plan.json")


@pytest.mark.parametrize("t", [0.0, 1.1, 2.5, 3.9])
def test_allocation_meets_the_net_wrench_exactly_when_no_bound_is_active(plan_tf5, t):
    ctrl = controller_for_plan(plan_tf5, "baseline")
    assert isinstance(ctrl, BaselineController)
    model = model_for(plan_tf5.params)
    ref = plan_tf5.initial_guess
    x = ref.state(t).copy()
    x[0:3] += [0.03, -0.02, 0.04]
    x[3:6] += [0.01, -0.02, 0.015]
    x[9:12] += [0.05, 0.0, -0.05]
    cmd = ctrl.command(t, x)
    wrench, _ = desired_wrench_body(plan_tf5.params, ctrl.gains, x, cmd.x_ref, ref.state_rate(t))
    assert not cmd.saturated.any()
    achieved = np.asarray(model.wrench(cmd.u)[0]).ravel()
    np.testing.assert_allclose(achieved, wrench, atol=1e-9)


def test_zero_error_on_the_polynomial_reference_gives_its_inputs(plan_tf5):
    ctrl = controller_for_plan(plan_tf5, "baseline")
    ref = plan_tf5.initial_guess
    for t in ref.t_s[::5]:
        cmd = ctrl.command(float(t), ref.state(t))
        np.testing.assert_allclose(cmd.u, ref.input(t), atol=1e-8)


def test_predicted_acceleration_is_what_the_allocated_forces_give(plan_tf5):
    ctrl = controller_for_plan(plan_tf5, "baseline")
    model = model_for(plan_tf5.params)
    x = plan_tf5.initial_guess.state(2.0) + 0.01
    cmd = ctrl.command(2.0, x)
    np.testing.assert_allclose(cmd.x_rate[6:12], model.rhs(x, cmd.u)[6:12], atol=1e-7)


def test_reset_clears_the_warm_start(plan_tf5):
    ctrl = controller_for_plan(plan_tf5, "baseline")
    x = plan_tf5.initial_guess.state(1.0)
    first = ctrl.command(1.0, x).u
    ctrl.command(1.0, x + 0.05)
    ctrl.reset()
    np.testing.assert_allclose(ctrl.command(1.0, x).u, first, atol=1e-9)
