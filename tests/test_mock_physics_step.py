"""The compiled physics step and batteries, and the scalar attitude and ODOMETRY arithmetic,
compute what the formulations they replace do, on generated states."""

from __future__ import annotations

import copy

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.mock.battery import (
    BatteryState,
    CompiledBatteries,
    LipoParams,
    RotorPowerParams,
    battery_step,
    electrical_power_w,
)
from groundstation.mock.payload_link import odometry_message
from groundstation.mock.physics import (
    PX4_LIKE_VEHICLE,
    MultiliftPhysics,
    VehicleCommand,
    attitude_quaternion,
    hover_formation_ned,
    rotation_to_quaternion,
)
from groundstation.mock.process import VIRTUAL_PAYLOAD_RATE_HZ
from groundstation.mock.virtual_payload import VIRTUAL_CABLE
from groundstation.model import PayloadParams, rotation_body_to_ned

N = 4
PARAMS = PayloadParams()
PHYSICS = {
    "payload": MultiliftPhysics(N, PARAMS),
    "alone": MultiliftPhysics(N, None),
    "200 Hz": MultiliftPhysics(N, PARAMS, dt_s=1.0 / 200.0),
    "PX4-like": MultiliftPhysics(N, PARAMS, PX4_LIKE_VEHICLE),
    "PX4-like alone": MultiliftPhysics(N, None, PX4_LIKE_VEHICLE),
}
FIELDS = (
    "veh_pos_ned_m",
    "veh_vel_ned_mps",
    "veh_thrust_ned_n",
    "veh_thrust_rate_ned_nps",
    "est_pos_ned_m",
    "est_vel_ned_mps",
    "est_acc_ned_mps2",
    "payload_x",
    "vel_integral_mps2",
    "yaw_rad",
    "tension_n",
)


def floats(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def vec3(lo: float, hi: float):
    return st.tuples(floats(lo, hi), floats(lo, hi), floats(lo, hi))


commands = st.builds(
    VehicleCommand,
    armed=st.booleans(),
    pos_ned_m=st.none() | vec3(-4.0, 1.0),
    vel_ned_mps=st.none() | vec3(-15.0, 15.0),
    acc_ned_mps2=st.none() | vec3(-8.0, 8.0),
    yaw_rad=floats(-3.2, 3.2),
)


@st.composite
def scenes(draw):
    """A physics state: the payload hung or resting (altitude from the ground to 3 m, tilted,
    moving), vehicles around their formation spots (cables slack to taut), any commands."""
    kind = draw(st.sampled_from(sorted(PHYSICS)))
    physics = copy.deepcopy(PHYSICS[kind])
    s = physics.state
    alt = draw(floats(-3.0, 0.3))
    x = np.array(
        [
            *draw(vec3(-1.0, 1.0))[:2],
            alt,
            *draw(vec3(-0.4, 0.4)),
            *draw(vec3(-3.0, 3.0)),
            *draw(vec3(-2.0, 2.0)),
        ]
    )
    x[2] = min(x[2], 0.0) - PARAMS.size_m[2] / 2 + draw(floats(-0.05, 0.05))
    s.payload_x = x
    spots = hover_formation_ned(PARAMS, x[0:3])
    offsets = np.array(draw(st.lists(vec3(-0.3, 0.3), min_size=N, max_size=N)))
    pos = spots + offsets
    pos[:, 2] = np.minimum(pos[:, 2], draw(floats(-0.05, 0.02)))
    s.veh_pos_ned_m = pos
    s.veh_vel_ned_mps = np.array(draw(st.lists(vec3(-5.0, 5.0), min_size=N, max_size=N)))
    s.veh_thrust_ned_n = np.array(draw(st.lists(vec3(-36.0, 10.0), min_size=N, max_size=N)))
    s.veh_thrust_rate_ned_nps = (
        np.array(draw(st.lists(vec3(-50.0, 50.0), min_size=N, max_size=N)))
        * [1.0, 1.0, 0.0]
        * (physics.vehicle.attitude_loop is not None)
    )
    physics.settle_estimate()
    s.vel_integral_mps2 = np.array(draw(st.lists(vec3(-6.0, 6.0), min_size=N, max_size=N)))
    s.yaw_rad = np.array(draw(st.lists(floats(-3.2, 3.2), min_size=N, max_size=N)))
    physics.wind_ned_mps = np.array([*draw(vec3(-10.0, 10.0))[:2], 0.0])
    cmds = draw(st.lists(commands, min_size=N, max_size=N))
    return physics, cmds


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_compiled_step_matches_the_numpy_formulation(scene):
    physics, cmds = scene
    reference = copy.deepcopy(physics)
    for _ in range(3):
        physics.step(cmds)
        reference.step_reference(cmds)
    for name in FIELDS:
        new, old = getattr(physics.state, name), getattr(reference.state, name)
        np.testing.assert_allclose(new, old, rtol=1e-9, atol=1e-9, err_msg=name)
    assert physics.state.time_s == reference.state.time_s


def test_compiled_step_flies_the_same_lift_off():
    """Four vehicles lift the payload off the ground: 4 s of steps, both formulations."""
    physics = MultiliftPhysics(N, PARAMS)
    reference = copy.deepcopy(physics)
    cmds = [VehicleCommand(True, tuple(t)) for t in hover_formation_ned(PARAMS, (0, 0, -1.5))]
    for _ in range(2000):
        physics.step(cmds)
        reference.step_reference(cmds)
    assert physics.state.payload_x[2] < -1.0  # lifted
    for name in FIELDS:
        new, old = getattr(physics.state, name), getattr(reference.state, name)
        np.testing.assert_allclose(new, old, rtol=1e-8, atol=1e-8, err_msg=name)


VIRTUAL = MultiliftPhysics(  # the virtual payload's: its soft cables, at the SITL fleet's rate
    N, PARAMS, cable=VIRTUAL_CABLE, dt_s=1.0 / VIRTUAL_PAYLOAD_RATE_HZ
)
PAYLOAD_FIELDS = ("veh_pos_ned_m", "veh_vel_ned_mps", "payload_x", "tension_n")


@settings(max_examples=200)
@given(scenes(), st.sampled_from(["virtual", "payload"]))
def test_compiled_payload_step_matches_the_numpy_formulation(scene, kind):
    """The payload alone (virtual-payload mode) on generated states: hung or resting, cables
    slack to taut, the vehicles moving, in wind."""
    drawn, _ = scene
    physics = copy.deepcopy(VIRTUAL if kind == "virtual" else PHYSICS["payload"])
    physics.state.payload_x = drawn.state.payload_x.copy()
    physics.wind_ned_mps = drawn.wind_ned_mps
    reference = copy.deepcopy(physics)
    pos, vel = drawn.state.veh_pos_ned_m, drawn.state.veh_vel_ned_mps
    for _ in range(3):
        physics.step_payload(pos, vel)
        reference.step_payload_reference(pos, vel)
        pos = pos + physics.dt_s * vel
    for name in PAYLOAD_FIELDS:
        new, old = getattr(physics.state, name), getattr(reference.state, name)
        np.testing.assert_allclose(new, old, rtol=1e-9, atol=1e-9, err_msg=name)
    assert physics.state.time_s == reference.state.time_s


def _attitude_quaternion_numpy(thrust: np.ndarray, yaw: float) -> np.ndarray:
    """The vehicle attitude as the mock formulated it in numpy (body −z along the thrust)."""
    mag = np.linalg.norm(thrust)
    z_b = -thrust / mag if mag > 1e-6 else np.array([0.0, 0.0, 1.0])
    y_b = np.cross(z_b, [np.cos(yaw), np.sin(yaw), 0.0])
    y_b /= max(np.linalg.norm(y_b), 1e-9)
    rot = np.column_stack([np.cross(y_b, z_b), y_b, z_b])
    return np.array(rotation_to_quaternion(rot))


@given(vec3(-40.0, 40.0), floats(-3.2, 3.2))
def test_scalar_attitude_quaternion_matches_numpy(thrust, yaw):
    expected = _attitude_quaternion_numpy(np.array(thrust), yaw)
    np.testing.assert_allclose(attitude_quaternion(np.array(thrust), yaw), expected, atol=1e-12)


@given(vec3(-3.2, 3.2))
def test_scalar_rotation_to_quaternion_rotates_as_the_matrix(euler):
    rot = rotation_body_to_ned(np.array(euler))
    w, x, y, z = rotation_to_quaternion(rot)
    from_q = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(from_q, rot, atol=1e-12)


@given(st.lists(floats(-3.2, 3.2), min_size=12, max_size=12))
def test_scalar_odometry_matches_the_numpy_rotation(x):
    x = np.array(x)
    msg = odometry_message(x, 1.0)
    rot = rotation_body_to_ned(x[3:6])
    np.testing.assert_allclose(msg.q, rotation_to_quaternion(rot), atol=1e-12)
    np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], rot.T @ x[6:9], atol=1e-12)
    assert (msg.x, msg.y, msg.z, msg.rollspeed) == (x[0], x[1], x[2], x[9])


BATTERY_SETUP = (LipoParams(), RotorPowerParams(), 1.0 / 500.0)
BATTERIES = CompiledBatteries(N, *BATTERY_SETUP)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            vec3(-40.0, 40.0),
            st.booleans(),
            floats(-0.1, 1.1),
            floats(0.0, 6000.0),
            floats(0.0, 3e5),
            floats(-50.0, 2000.0),
        ),
        min_size=N,
        max_size=N,
    ),
)
def test_compiled_batteries_match_the_scalar_battery_step(vehicles):
    pack, rotor, dt = BATTERY_SETUP
    batteries = BATTERIES
    thrust = np.array([v[0] for v in vehicles])
    states = [
        BatteryState(soc, 11.0, 1.0, 11.0, mah, joules) for _, _, soc, mah, joules, _ in vehicles
    ]
    new = batteries(thrust, [float(v[1]) for v in vehicles], states)
    for (t, armed, *_), state, got in zip(vehicles, states, new, strict=True):
        power = electrical_power_w(float(np.linalg.norm(t)), armed, rotor)
        np.testing.assert_allclose(
            got, battery_step(state, power, dt, pack), rtol=1e-12, atol=1e-12
        )
