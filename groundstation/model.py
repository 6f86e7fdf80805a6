"""The payload model: parameters, cable geometry and the 6-DoF dynamics, written once.

Frames and conventions (see docs/DESIGN.md):

- world frame: local NED, metres; gravity is +z;
- payload body frame: FRD; attitude Ω = [φ, θ, ψ] (3-2-1 Euler), R_L2e = Rz(ψ)·Ry(θ)·Rx(φ);
- state x = [p_ned (3), Ω (3), v_ned (3), ω_body (3)], 12 entries;
- input u = [T_1, β_1, …, T_n, β_n]: tension (N) and sector angle (rad) of each cable;
- cable force on the payload, body frame: f_i = T_i·[sin α cos β_i, sin α sin β_i, −cos α].

Everything numeric (collocation defects, Jacobians for the sweep, the simulator's and the
mock's right-hand side) is derived from the one symbolic expression in :func:`_rigid_body_rhs`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields
from functools import cache, cached_property

import casadi as ca
import numpy as np

from groundstation.compiled import Pointwise
from groundstation.tomlfile import is_finite_number

GRAVITY_MPS2 = 9.81
STATE_SIZE = 12
STATE_NAMES = (
    "north_m",
    "east_m",
    "down_m",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "v_north_mps",
    "v_east_mps",
    "v_down_mps",
    "p_radps",
    "q_radps",
    "r_radps",
)

# Table 2 of the paper: attachment points from the CM, body frame (FRD), metres.
PAPER_ATTACHMENTS_BODY_M = (
    (0.115, -0.090, -0.203),
    (0.115, 0.090, -0.203),
    (-0.115, 0.090, -0.203),
    (-0.115, -0.090, -0.203),
)


MIN_CABLES = 3
MAX_CABLES = 16  # a bound checked when a file is read: no file builds a model of 1000 cables


def _within(v, lo: float, hi: float, closed: bool = False) -> bool:
    """A finite number in (lo, hi], or [lo, hi] when `closed`."""
    return is_finite_number(v) and (lo <= v if closed else lo < v) and v <= hi


def _number(v) -> float:
    if not is_finite_number(v):
        raise ValueError(v)
    return float(v)


def _vec3(value) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ValueError(value)
    return tuple(_number(c) for c in value)


def _as_shape(value, shape: str):
    """A parameter read from a file, as `shape`: number, vec3, points or per-cable."""
    if shape == "number":
        return _number(value)
    if shape == "per-cable":
        if isinstance(value, list | tuple):
            return tuple(_number(v) for v in value)
        return _number(value)
    if not isinstance(value, list | tuple):
        raise ValueError(value)
    if shape == "vec3":
        return _vec3(value)
    if len(value) > MAX_CABLES:
        raise ValueError(value)
    return tuple(_vec3(p) for p in value)


def _short(value) -> str:
    text = repr(value) if not isinstance(value, list | tuple) else f"a list of {len(value)}"
    return text if len(text) <= 60 else text[:57] + "..."


_PARAM_SHAPES = {
    "mass_kg": "number",
    "inertia_kgm2": "vec3",
    "attachments_body_m": "points",
    "cone_angle_deg": "number",
    "cable_length_m": "number",
    "tension_max_n": "number",
    "sector_center_deg": "per-cable",
    "sector_width_deg": "per-cable",
    "size_m": "vec3",
}
_SHAPE_TEXT = {
    "number": "a finite number",
    "vec3": "three finite numbers",
    "points": f"{MIN_CABLES} to {MAX_CABLES} points [x_m, y_m, z_m] of finite numbers",
    "per-cable": "a finite number, or one per cable",
}


@dataclass(frozen=True)
class PayloadParams:
    """Payload and cable parameters (paper Tables 1–2 by default).

    `sector_center_deg` is the magnitude of the sector centre angle, one value for all cables
    or one per cable; each cable's centre is placed in its own attachment point's quadrant
    (see :meth:`sector_centers_rad`). `sector_width_deg` is the full width Δβ of each sector.
    """

    mass_kg: float = 0.815
    inertia_kgm2: tuple[float, float, float] = (0.0170, 0.0287, 0.0106)
    attachments_body_m: tuple[tuple[float, float, float], ...] = PAPER_ATTACHMENTS_BODY_M
    cone_angle_deg: float = 37.0
    cable_length_m: float = 2.1
    tension_max_n: float = 4.5
    sector_center_deg: float | tuple[float, ...] = 35.2
    sector_width_deg: float | tuple[float, ...] = 30.0
    size_m: tuple[float, float, float] = (0.3525, 0.298, 0.325)  # length, width, height

    def __post_init__(self) -> None:
        g = self.attachments_body_m
        checks = [
            ("mass_kg", _within(self.mass_kg, 0, 1000), "(0, 1000] kg"),
            (
                "inertia_kgm2",
                len(self.inertia_kgm2) == 3 and all(_within(v, 0, 1000) for v in self.inertia_kgm2),
                "three in (0, 1000] kg·m²",
            ),
            (
                "attachments_body_m",
                MIN_CABLES <= len(g) <= MAX_CABLES
                and all(len(p) == 3 and all(_within(c, -10, 10, True) for c in p) for p in g),
                f"{MIN_CABLES} to {MAX_CABLES} points of three numbers in [-10, 10] m",
            ),
            (
                "cone_angle_deg",
                _within(self.cone_angle_deg, 0, 80) and self.cone_angle_deg < 80,
                "(0, 80)",
            ),
            ("cable_length_m", _within(self.cable_length_m, 0, 100), "(0, 100] m"),
            ("tension_max_n", _within(self.tension_max_n, 0, 10_000), "(0, 10000] N"),
            (
                "sector_center_deg",
                self._per_cable_ok(self.sector_center_deg, 0, 90, True),
                "[0, 90], one value or one per cable",
            ),
            (
                "sector_width_deg",
                self._per_cable_ok(self.sector_width_deg, 0, 90, False),
                "(0, 90), one value or one per cable",
            ),
            (
                "size_m",
                len(self.size_m) == 3 and all(_within(v, 0, 100) for v in self.size_m),
                "three in (0, 100] m",
            ),
        ]
        for name, ok, allowed in checks:
            if not ok:
                value = getattr(self, name)
                shown = f"{len(value)} points" if name == "attachments_body_m" else repr(value)
                raise ValueError(f"payload parameter {name} = {shown}: allowed {allowed}")

    def _per_cable_ok(self, value, lo: float, hi: float, closed: bool) -> bool:
        values = value if isinstance(value, tuple) else (value,)
        if isinstance(value, tuple) and len(value) != len(self.attachments_body_m):
            return False
        return all(
            is_finite_number(v) and ((lo <= v <= hi) if closed else (lo < v < hi)) for v in values
        )

    def _per_cable(self, value) -> np.ndarray:
        return np.broadcast_to(np.asarray(value, dtype=float), (self.n_cables,)).copy()

    @property
    def n_cables(self) -> int:
        return len(self.attachments_body_m)

    @property
    def input_size(self) -> int:
        return 2 * self.n_cables

    @property
    def cone_angle_rad(self) -> float:
        return math.radians(self.cone_angle_deg)

    @property
    def attachments_array_m(self) -> np.ndarray:
        """Attachment points, shape (n, 3), body frame, metres."""
        return np.array(self.attachments_body_m, dtype=float)

    def sector_centers_rad(self) -> np.ndarray:
        """Sector centre β_c of each cable, in the quadrant of its attachment point.

        The angle magnitude is `sector_center_deg` measured from the body x axis toward the
        attachment's own side: a point at (+x, −y) gets −β_c, at (−x, +y) 180° − β_c, and so
        on. Copying 35.2° to every cable would pull all cables the same way and leave a net
        horizontal force at hover.
        """
        out = []
        for c, (gx, gy, _) in zip(
            np.radians(self._per_cable(self.sector_center_deg)),
            self.attachments_body_m,
            strict=True,
        ):
            base = c if gx >= 0 else math.pi - c
            out.append(base if gy >= 0 else -base)
        return np.array(out)

    def sector_bounds_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper sector angle of each cable (rad)."""
        half = np.radians(self._per_cable(self.sector_width_deg)) / 2
        centers = self.sector_centers_rad()
        return centers - half, centers + half

    def hover_tension_n(self) -> float:
        """Equal tension holding the payload still: m·g / (n·cos α)."""
        return self.mass_kg * GRAVITY_MPS2 / (self.n_cables * math.cos(self.cone_angle_rad))

    def hover_input(self) -> np.ndarray:
        """u at hover: equal tensions, every cable at its sector centre."""
        u = np.empty(self.input_size)
        u[0::2] = self.hover_tension_n()
        u[1::2] = self.sector_centers_rad()
        return u

    def to_dict(self) -> dict:
        d = asdict(self)
        d["inertia_kgm2"] = list(self.inertia_kgm2)
        d["attachments_body_m"] = [list(g) for g in self.attachments_body_m]
        d["size_m"] = list(self.size_m)
        for key in ("sector_center_deg", "sector_width_deg"):
            if isinstance(d[key], tuple):
                d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, data: dict, source: str = "payload parameters") -> PayloadParams:
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict):
            raise ValueError(f"{source}: must be a table of payload parameters")
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown field(s) {unknown}; allowed {sorted(known)}")
        kw = {}
        for key, value in data.items():
            shape = _PARAM_SHAPES[key]
            try:
                kw[key] = _as_shape(value, shape)
            except (TypeError, ValueError):
                raise ValueError(
                    f"{source}: {key} = {_short(value)}: allowed {_SHAPE_TEXT[shape]}"
                ) from None
        try:
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from exc

    def with_overrides(self, overrides: dict, source: str) -> PayloadParams:
        if not isinstance(overrides, dict):
            raise ValueError(f"{source}: must be a table of payload parameters")
        merged = self.to_dict() | overrides
        return PayloadParams.from_dict(merged, source)

    def model_hash(self) -> str:
        """SHA-256 over the canonical JSON of the parameters (what a plan is tied to)."""
        canon = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()


def rotation_body_to_ned(euler: ca.SX | np.ndarray):
    """R_L2e = Rz(ψ)·Ry(θ)·Rx(φ) for Ω = [φ, θ, ψ]; symbolic, or numeric of shape (…, 3) to
    (…, 3, 3)."""
    lib = ca if isinstance(euler, ca.SX | ca.MX) else np
    batch = lib is np and np.ndim(euler) > 1
    if batch:
        euler = np.moveaxis(np.asarray(euler, dtype=float), -1, 0)
    phi, theta, psi = euler[0], euler[1], euler[2]
    cf, sf = lib.cos(phi), lib.sin(phi)
    ct, st = lib.cos(theta), lib.sin(theta)
    cp, sp = lib.cos(psi), lib.sin(psi)
    rows = [
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ]
    if lib is ca:
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    rot = np.array(rows, dtype=float)
    return np.moveaxis(rot, (0, 1), (-2, -1)) if batch else rot


def euler_rate_matrix(euler: ca.SX):
    """W_L of Eq. (4): Ω̇ = W_L·ω."""
    phi, theta = euler[0], euler[1]
    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, tt = ca.cos(theta), ca.tan(theta)
    return ca.vertcat(
        ca.horzcat(1, sf * tt, cf * tt),
        ca.horzcat(0, cf, -sf),
        ca.horzcat(0, sf / ct, cf / ct),
    )


def cable_directions_body(u, cone_angle_rad: float, n: int):
    """Unit cable directions (payload → vehicle) in the body frame, shape (3, n), symbolic."""
    s, c = math.sin(cone_angle_rad), math.cos(cone_angle_rad)
    cols = [ca.vertcat(s * ca.cos(u[2 * i + 1]), s * ca.sin(u[2 * i + 1]), -c) for i in range(n)]
    return ca.horzcat(*cols)


def _net_wrench_body(params: PayloadParams, forces_body):
    """[F; M]: net force and moment about the CM of the point forces (3, n), body frame."""
    moment = ca.SX.zeros(3, 1) if isinstance(forces_body, ca.SX) else ca.MX.zeros(3, 1)
    for i, g in enumerate(params.attachments_body_m):
        moment += ca.cross(ca.DM(g), forces_body[:, i])
    return ca.vertcat(ca.sum2(forces_body), moment)


def _rigid_body_rhs(params: PayloadParams, x, forces_body, force_ext_ned):
    """ẋ for body-frame point forces at the attachment points plus a world-frame force.

    This is the one expression of Eqs. (2)–(4); everything else is derived from it.
    `forces_body` is (3, n): the force each cable applies at its attachment point.
    """
    m = params.mass_kg
    inertia = ca.diag(ca.DM(params.inertia_kgm2))
    euler, v, omega = x[3:6], x[6:9], x[9:12]
    rot = rotation_body_to_ned(euler)
    wrench = _net_wrench_body(params, forces_body)
    net_force_body, moment_body = wrench[0:3], wrench[3:6]
    accel_ned = (rot @ net_force_body + force_ext_ned) / m + ca.DM([0, 0, GRAVITY_MPS2])
    omega_dot = ca.solve(inertia, moment_body - ca.cross(omega, inertia @ omega))
    return ca.vertcat(v, euler_rate_matrix(euler) @ omega, accel_ned, omega_dot)


@dataclass(frozen=True)
class PayloadModel:
    """CasADi functions derived from the one model for a given parameter set.

    - `f(x, u) → ẋ`: the planning model (cable forces by tension and sector angle);
    - `f_ext(x, u, F_ned) → ẋ` with an extra world-frame force (drag, gusts);
    - `jacobians(x, u) → (f_x, f_u)`;
    - `f_forces(x, F_body(3×n), F_ned) → ẋ` for arbitrary cable forces (the mock's cables);
    - `wrench(u) → [F_body; M_body]`, the net cable force and moment on the payload.
    """

    params: PayloadParams

    def __reduce__(self):
        # Pickles as its parameters (CasADi symbols do not pickle); functions rebuild on use.
        return (PayloadModel, (self.params,))

    @cached_property
    def _symbols(self):
        n = self.params.n_cables
        x = ca.SX.sym("x", STATE_SIZE)
        u = ca.SX.sym("u", 2 * n)
        f_ext = ca.SX.sym("F_ext_ned", 3)
        forces = ca.SX.sym("F_body", 3, n)
        dirs = cable_directions_body(u, self.params.cone_angle_rad, n)
        cable_forces = dirs @ ca.diag(u[0::2])
        return x, u, f_ext, forces, cable_forces

    @cached_property
    def f_ext(self) -> ca.Function:
        x, u, f_ext, _, cable_forces = self._symbols
        xdot = _rigid_body_rhs(self.params, x, cable_forces, f_ext)
        return ca.Function("f_ext", [x, u, f_ext], [xdot], ["x", "u", "F_ext_ned"], ["xdot"])

    @cached_property
    def f(self) -> ca.Function:
        x, u, _, _, _ = self._symbols
        xdot = self.f_ext(x, u, ca.DM.zeros(3))
        return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])

    @cached_property
    def jacobians(self) -> ca.Function:
        x, u, _, _, _ = self._symbols
        xdot = self.f(x, u)
        return ca.Function(
            "payload_jacobians",
            [x, u],
            [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
            ["x", "u"],
            ["f_x", "f_u"],
        )

    @cached_property
    def jacobians_pointwise(self) -> Pointwise:
        """:attr:`jacobians` over many points, compiled: x (N, 12), u (N, 2n) → f_x, f_u."""
        return Pointwise(self.jacobians)

    @cached_property
    def jacobians_placed(self) -> ca.Function:
        """(f_x, f_u) at (x, u) with the vehicles *placed*, as the flight software places
        them: vehicle i held at r_i = p + R(g_i + L·d_i(β_i)) of the pose x, each cable
        pulling T_i along its actual direction from its attachment point to r_i. Equal to
        :attr:`jacobians` in f_u; in f_x it adds what the body-frame forces leave out: a
        payload turned or moved under fixed vehicles tilts its cables, a restoring wrench
        (the attitude's pendulum modes, 1.5–1.8 Hz for the paper's payload)."""
        x, u, _, _, _ = self._symbols
        p = self.params
        pose = ca.SX.sym("pose", STATE_SIZE)  # the pose the vehicles are placed around
        rot, rot_placed = rotation_body_to_ned(x[3:6]), rotation_body_to_ned(pose[3:6])
        dirs = cable_directions_body(u, p.cone_angle_rad, p.n_cables)
        forces = []
        for i, g in enumerate(p.attachments_body_m):
            g = ca.DM(g)
            span = pose[0:3] + rot_placed @ (g + p.cable_length_m * dirs[:, i]) - x[0:3] - rot @ g
            forces.append(rot.T @ (u[2 * i] * span / ca.norm_2(span)))
        xdot = _rigid_body_rhs(p, x, ca.horzcat(*forces), ca.DM.zeros(3))
        # differentiated with the vehicles held where they were placed, then placed at x
        jac_x, jac_u = (ca.substitute(ca.jacobian(xdot, v), pose, x) for v in (x, u))
        return ca.Function(
            "payload_jacobians_placed", [x, u], [jac_x, jac_u], ["x", "u"], ["f_x", "f_u"]
        )

    @cached_property
    def jacobians_placed_pointwise(self) -> Pointwise:
        """:attr:`jacobians_placed` over many points, compiled (as :attr:`jacobians_pointwise`)."""
        return Pointwise(self.jacobians_placed)

    @cached_property
    def f_forces(self) -> ca.Function:
        x, _, f_ext, forces, _ = self._symbols
        xdot = _rigid_body_rhs(self.params, x, forces, f_ext)
        return ca.Function(
            "f_forces", [x, forces, f_ext], [xdot], ["x", "F_body", "F_ext_ned"], ["xdot"]
        )

    @cached_property
    def wrench(self) -> ca.Function:
        """Net cable force and moment about the CM, body frame: [F (3); M (3)]."""
        _, u, _, _, cable_forces = self._symbols
        w = _net_wrench_body(self.params, cable_forces)
        return ca.Function("wrench", [u], [w, ca.jacobian(w, u)], ["u"], ["wrench", "dwrench_du"])

    @cached_property
    def wrench_matrix(self) -> np.ndarray:
        """G (6, 3n): [F; M] = G·vec(f_1 … f_n), derived from the symbolic model (it is linear)."""
        _, _, _, forces, _ = self._symbols
        w = _net_wrench_body(self.params, forces)
        jac = ca.Function("wrench_matrix", [forces], [ca.jacobian(w, ca.vec(forces))])
        return np.asarray(jac(np.zeros((3, self.params.n_cables))))

    def wrench_and_jacobian(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Numeric [F; M] (6,) of the cables on the payload, body frame, and d[F; M]/du (6, 2n);
        for u of shape (…, 2n), shapes (…, 6) and (…, 6, 2n).

        The fast path of :attr:`wrench` for real-time allocation: G·vec(T_i d_i(β_i)) with
        the exact derivatives, about ten numpy operations.
        """
        u = np.asarray(u, dtype=float)
        tension, beta = u[..., 0::2], u[..., 1::2]
        units = self.cable_units_body(beta)
        d_units = np.zeros_like(units)  # d(unit)/dβ
        d_units[..., 0], d_units[..., 1] = -units[..., 1], units[..., 0]
        g = self._wrench_blocks
        jac = np.empty((*u.shape[:-1], 6, u.shape[-1]))
        jac[..., 0::2] = np.einsum("wnk,...nk->...wn", g, units)
        jac[..., 1::2] = np.einsum("wnk,...nk->...wn", g, d_units) * tension[..., None, :]
        return (jac[..., 0::2] @ tension[..., None])[..., 0], jac

    @cached_property
    def _wrench_blocks(self) -> np.ndarray:
        return self.wrench_matrix.reshape(6, self.params.n_cables, 3)

    def cable_units_body(self, beta_rad: np.ndarray) -> np.ndarray:
        """Unit cable directions (payload → vehicle), shape (n, 3) (or (…, n, 3) for β of
        shape (…, n)), body frame."""
        a = self.params.cone_angle_rad
        beta_rad = np.asarray(beta_rad, dtype=float)
        units = np.empty((*beta_rad.shape, 3))
        units[..., 0] = math.sin(a) * np.cos(beta_rad)
        units[..., 1] = math.sin(a) * np.sin(beta_rad)
        units[..., 2] = -math.cos(a)
        return units

    def cable_forces_body(self, u: np.ndarray) -> np.ndarray:
        """Cable forces on the payload, shape (n, 3), body frame, N."""
        u = np.asarray(u, dtype=float)
        return self.cable_units_body(u[1::2]) * u[0::2, None]

    def rhs(self, x: np.ndarray, u: np.ndarray, force_ext_ned=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Numeric ẋ from the symbolic model."""
        return np.asarray(self.f_ext(x, u, force_ext_ned)).ravel()


@cache
def model_for(params: PayloadParams) -> PayloadModel:
    """The model for `params`: one per parameter set, its functions built on first use."""
    return PayloadModel(params)


__all__ = [
    "GRAVITY_MPS2",
    "PAPER_ATTACHMENTS_BODY_M",
    "STATE_NAMES",
    "STATE_SIZE",
    "PayloadModel",
    "PayloadParams",
    "model_for",
    "rotation_body_to_ned",
]
