"""Cable forces → vehicle setpoints: geometry at hover, derivatives against finite differences."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from groundstation.control.factory import controller_for_plan
from groundstation.control.kinematics import CableGeometry, setpoints_for, vehicle_setpoints
from groundstation.model import PayloadParams, model_for, rotation_body_to_ned
from groundstation.planning.planfile import load_plan


def test_hover_vehicles_sit_one_cable_length_out_along_the_cone():
    params = PayloadParams()
    geom = CableGeometry.from_params(params)
    x = np.zeros(12)
    x[0:3] = [1.0, 2.0, -3.0]
    u = params.hover_input()
    z = np.zeros_like(u)
    sp = vehicle_setpoints(geom, x, np.zeros(12), u, z, z)
    anchor = x[0:3] + params.attachments_array_m
    cable = sp.pos_ned_m - anchor
    np.testing.assert_allclose(np.linalg.norm(cable, axis=1), params.cable_length_m)
    cos_cone = -cable[:, 2] / params.cable_length_m
    np.testing.assert_allclose(cos_cone, math.cos(params.cone_angle_rad))
    assert np.all(sp.vel_ned_mps == 0) and np.all(sp.acc_ned_mps2 == 0)


def _u_of_t(params, t):
    """Smooth, sector-respecting inputs: hover plus slow sinusoids in T and β."""
    u = params.hover_input()
    k = np.arange(params.n_cables)
    u[0::2] += 0.2 * np.sin(1.3 * t + k)
    u[1::2] += 0.15 * np.sin(2.1 * t + 0.7 * k)
    return u


def _u_derivs(params, t):
    k = np.arange(params.n_cables)
    du, ddu = np.zeros(params.input_size), np.zeros(params.input_size)
    du[0::2] = 0.2 * 1.3 * np.cos(1.3 * t + k)
    du[1::2] = 0.15 * 2.1 * np.cos(2.1 * t + 0.7 * k)
    ddu[0::2] = -0.2 * 1.3**2 * np.sin(1.3 * t + k)
    ddu[1::2] = -0.15 * 2.1**2 * np.sin(2.1 * t + 0.7 * k)
    return du, ddu


def test_velocity_and_acceleration_match_finite_differences_of_position():
    params = PayloadParams()
    model = model_for(params)
    geom = CableGeometry.from_params(params)
    x0 = np.zeros(12)
    x0[6:9] = [0.4, -0.2, 0.1]
    x0[9:12] = [0.3, -0.2, 0.25]
    sol = solve_ivp(
        lambda t, x: model.rhs(x, _u_of_t(params, t)),
        (0.0, 1.0),
        x0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )

    def setpoints(t):
        x = sol.sol(t)
        u = _u_of_t(params, t)
        du, ddu = _u_derivs(params, t)
        return vehicle_setpoints(geom, x, model.rhs(x, u), u, du, ddu)

    h = 1e-4
    for t in (0.3, 0.55, 0.8):
        mid, lo, hi = setpoints(t), setpoints(t - h), setpoints(t + h)
        vel_fd = (hi.pos_ned_m - lo.pos_ned_m) / (2 * h)
        acc_fd = (hi.pos_ned_m - 2 * mid.pos_ned_m + lo.pos_ned_m) / h**2
        acc_fd_from_vel = (hi.vel_ned_mps - lo.vel_ned_mps) / (2 * h)
        np.testing.assert_allclose(mid.vel_ned_mps, vel_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(mid.acc_ned_mps2, acc_fd_from_vel, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(mid.acc_ned_mps2, acc_fd, rtol=1e-4, atol=1e-3)


def test_cable_direction_matches_the_models_cable_force(missions_dir):
    plan = load_plan(missions_dir / "plans" / "paper-tf2.8.plan.json")
    ctrl = controller_for_plan(plan, "ldp")
    geom = CableGeometry.from_params(plan.params)
    x = plan.trajectory.state(1.4) + 0.01
    cmd = ctrl.command(1.4, x)
    sp = setpoints_for(cmd, geom)
    rot = rotation_body_to_ned(x[3:6])
    anchors = x[0:3] + plan.params.attachments_array_m @ rot.T
    forces_ned = model_for(plan.params).cable_forces_body(cmd.u) @ rot.T
    unit = forces_ned / np.linalg.norm(forces_ned, axis=1, keepdims=True)
    np.testing.assert_allclose(sp.pos_ned_m, anchors + plan.params.cable_length_m * unit)


@pytest.mark.parametrize("t", [0.7, 2.5, 4.2])
def test_setpoints_along_the_plan_follow_its_rates(missions_dir, t):
    """With zero error, the setpoint velocity is the rate of the setpoint position along x*(t)."""
    plan = load_plan(missions_dir / "plans" / "paper-tf5.plan.json")
    ctrl = controller_for_plan(plan, "ldp")
    geom = CableGeometry.from_params(plan.params)

    def at(tt):
        return setpoints_for(ctrl.command(tt, ctrl.command(tt, np.zeros(12)).x_ref.copy()), geom)

    h = 1e-4
    vel_fd = (at(t + h).pos_ned_m - at(t - h).pos_ned_m) / (2 * h)
    # The plan's x* is a collocation interpolant: v and ṗ agree to its accuracy, not exactly.
    np.testing.assert_allclose(at(t).vel_ned_mps, vel_fd, atol=5e-3)
