"""Mock physics without sockets: hover tensions, power per vehicle, a tilted formation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.mock.battery import RotorPowerParams, electrical_power_w
from groundstation.mock.physics import MultiliftPhysics, VehicleCommand, hover_formation_ned
from groundstation.model import GRAVITY_MPS2, PayloadParams

HOVER_NED_M = (0.0, 0.0, -1.5)
SETTLE_S = 26.0  # PX4's horizontal velocity integrator (0.4) is slow: let it converge


def fly_to(physics: MultiliftPhysics, targets: np.ndarray, seconds: float) -> None:
    cmds = [VehicleCommand(True, tuple(t)) for t in targets]
    for _ in range(int(seconds / physics.dt_s)):
        physics.step(cmds)


def powers_w(physics: MultiliftPhysics) -> np.ndarray:
    rotor = RotorPowerParams()
    return np.array([electrical_power_w(t, True, rotor) for t in physics.thrust_magnitude_n()])


@pytest.fixture(scope="module")
def mock_hovering():
    """Four vehicles lift the payload from the ground into the equal-tension formation."""
    params = PayloadParams()
    physics = MultiliftPhysics(4, params, dt_s=1.0 / 400.0)
    x0 = physics.state.payload_x.copy()
    fly_to(physics, hover_formation_ned(params, HOVER_NED_M), SETTLE_S)
    return params, physics, x0


def test_payload_rests_on_the_ground_before_lift_off():
    params = PayloadParams()
    physics = MultiliftPhysics(4, params, dt_s=1.0 / 400.0)
    fly_to(physics, physics.state.veh_pos_ned_m.copy(), 1.0)  # armed, idle on the ground
    x = physics.state.payload_x
    assert x[2] == pytest.approx(-params.size_m[2] / 2, abs=0.005)
    assert np.allclose(x[3:], 0.0, atol=1e-3)
    assert np.all(physics.state.tension_n == 0.0)  # slack cables pull nothing


def test_equal_tension_hover_settles_to_mg_over_4_cos_alpha(mock_hovering):
    params, physics, x0 = mock_hovering
    expected = params.mass_kg * GRAVITY_MPS2 / (4 * math.cos(params.cone_angle_rad))
    tension = physics.state.tension_n
    assert np.all(np.abs(tension / expected - 1.0) < 0.02), (tension, expected)
    x = physics.state.payload_x
    assert np.allclose(x[0:2], HOVER_NED_M[0:2], atol=0.02)
    assert x[2] < x0[2] - 1.0  # lifted well off the ground
    assert np.allclose(x[3:6], 0.0, atol=0.01)  # level
    power = powers_w(physics)
    assert np.ptp(power) / power.mean() < 0.005  # the same power on all four
    assert 180.0 < power.mean() < 200.0  # ≈190 W, the paper's Table 5


def test_tilted_formation_loads_one_cable_and_its_vehicle_draws_more(mock_hovering):
    params, physics, _ = mock_hovering
    hover_power = powers_w(physics)
    # Tilt the cable cone by 8° so vehicle 0 rises and the others lean away from it.
    beta0 = params.sector_centers_rad()[0]
    axis = np.array([-math.sin(beta0), math.cos(beta0), 0.0])
    a = math.radians(8.0)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    tilt = np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k
    targets = hover_formation_ned(params, HOVER_NED_M, tilt=tilt)
    assert targets[0, 2] < hover_formation_ned(params, HOVER_NED_M)[0, 2]  # 0 is higher
    fly_to(physics, targets, 12.0)
    tension = physics.state.tension_n
    power = powers_w(physics)
    assert int(np.argmax(tension)) == 0
    assert int(np.argmax(power)) == 0
    assert power[0] > hover_power[0] + 3.0
    assert list(np.argsort(power)) == list(np.argsort(tension))  # power rises with tension
