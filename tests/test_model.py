"""The payload model: hover equilibrium, sector placement, Jacobians, parameter handling."""

import math

import numpy as np
import pytest

from groundstation.model import GRAVITY_MPS2, PayloadParams, model_for, rotation_body_to_ned


def ring_attachments(n: int, radius_m: float = 0.146, z_m: float = -0.203):
    az = np.radians(np.arange(n) * 360.0 / n + 180.0 / n)
    return tuple((radius_m * math.cos(a), radius_m * math.sin(a), z_m) for a in az)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_hover_equilibrium_has_equal_tensions_and_no_residual(n):
    params = PayloadParams() if n == 4 else ring_attachments_params(n)
    model = model_for(params)
    u = params.hover_input()
    expected = params.mass_kg * GRAVITY_MPS2 / (n * math.cos(math.radians(37.0)))
    assert np.allclose(u[0::2], expected)
    assert np.max(np.abs(model.rhs(np.zeros(12), u))) < 1e-12


def ring_attachments_params(n: int) -> PayloadParams:
    points = ring_attachments(n)
    centers = tuple(
        math.degrees(math.atan2(abs(gy), gx if gx >= 0 else -gx)) for gx, gy, _ in points
    )
    return PayloadParams(attachments_body_m=points, sector_center_deg=centers)


def test_sector_centres_follow_the_attachment_quadrants():
    params = PayloadParams()
    centers = params.sector_centers_rad()
    for beta, (gx, gy, _) in zip(centers, params.attachments_body_m, strict=True):
        assert np.sign(math.cos(beta)) == np.sign(gx)
        assert np.sign(math.sin(beta)) == np.sign(gy)
    assert np.allclose(np.degrees(np.abs(centers)), [35.2, 35.2, 144.8, 144.8])


def test_literal_sector_centre_in_cable_order_does_not_balance():
    params = PayloadParams()
    model = model_for(params)
    literal = params.hover_input()
    literal[1::2] = math.radians(35.2)
    xdot = model.rhs(np.zeros(12), literal)
    assert np.linalg.norm(xdot[6:8]) > 1.0  # net horizontal acceleration, m/s²
    assert np.linalg.norm(xdot[9:12]) > 1.0  # net angular acceleration, rad/s²


def test_jacobians_match_finite_differences():
    params = PayloadParams()
    model = model_for(params)
    rng = np.random.default_rng(3)
    x = rng.normal(0, 0.2, 12)
    u = params.hover_input() + rng.normal(0, 0.1, 8)
    f_x, f_u = (np.asarray(j) for j in model.jacobians(x, u))
    eps = 1e-6
    fd_x = np.stack(
        [(model.rhs(x + eps * e, u) - model.rhs(x - eps * e, u)) / (2 * eps) for e in np.eye(12)],
        axis=1,
    )
    fd_u = np.stack(
        [(model.rhs(x, u + eps * e) - model.rhs(x, u - eps * e)) / (2 * eps) for e in np.eye(8)],
        axis=1,
    )
    assert np.allclose(f_x, fd_x, atol=1e-6)
    assert np.allclose(f_u, fd_u, atol=1e-6)


def test_general_force_model_equals_cable_model():
    params = PayloadParams()
    model = model_for(params)
    rng = np.random.default_rng(4)
    x = rng.normal(0, 0.3, 12)
    u = params.hover_input() + rng.normal(0, 0.2, 8)
    forces = model.cable_forces_body(u).T
    via_forces = np.asarray(model.f_forces(x, forces, [0.1, -0.2, 0.3])).ravel()
    assert np.allclose(via_forces, model.rhs(x, u, [0.1, -0.2, 0.3]), atol=1e-12)


def test_rotation_is_zyx_and_orthonormal():
    r = rotation_body_to_ned(np.array([0.1, -0.2, 0.3]))
    assert np.allclose(r @ r.T, np.eye(3))
    yaw = rotation_body_to_ned(np.array([0.0, 0.0, math.pi / 2]))
    assert np.allclose(yaw @ [1, 0, 0], [0, 1, 0])  # body x points east at yaw 90°


def test_params_round_trip_and_hash():
    p = PayloadParams(sector_center_deg=(30.0, 35.0, 40.0, 45.0))
    assert PayloadParams.from_dict(p.to_dict()) == p
    assert p.model_hash() == PayloadParams.from_dict(p.to_dict()).model_hash()
    assert p.model_hash() != PayloadParams().model_hash()


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("mass_kg", -1.0, "(0, 1000] kg"),
        ("mass_kg", "heavy", "a finite number"),
        ("attachments_body_m", [[0.1, 0.1, -0.2]] * 1000, "3 to 16 points"),
        ("cone_angle_deg", 95.0, "(0, 80)"),
        ("sector_width_deg", (10.0, 20.0), "one per cable"),
    ],
)
def test_bad_params_name_field_and_range(field, value, allowed):
    with pytest.raises(ValueError) as err:
        PayloadParams.from_dict({field: value}, "mission.toml")
    assert field in str(err.value) and allowed in str(err.value)
    assert "mission.toml" in str(err.value)


def test_numeric_wrench_and_jacobian_match_the_symbolic_model():
    params = PayloadParams()
    model = model_for(params)
    rng = np.random.default_rng(5)
    for u in (params.hover_input() + rng.normal(0, 0.3, 8), np.zeros(8)):
        w_sym, j_sym = (np.asarray(a) for a in model.wrench(u))
        w_num, j_num = model.wrench_and_jacobian(u)
        assert np.allclose(w_num, w_sym.ravel(), atol=1e-12)
        assert np.allclose(j_num, j_sym, atol=1e-12)


def test_every_payload_parameter_has_a_file_shape():
    """from_dict reads each field by its declared shape; a new field must declare one."""
    from dataclasses import fields

    from groundstation import model

    assert set(model._PARAM_SHAPES) == {f.name for f in fields(PayloadParams)}
