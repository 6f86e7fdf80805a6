"""The multilift as a Foxglove 3D scene, built from the recorder's own per-tick messages.

Frames (`foxglove.FrameTransforms` on `/tf`, every tick): `enu` (the display frame, z up) →
`ned` (PX4's local NED, a fixed rotation) → `payload` (FRD body, the estimate's pose),
`ned` → `vehicle<slot>` (telemetry position, orientation unknown: identity), `ned` →
`reference` (the controller's reference pose, while there is one).

Entities (`foxglove.SceneUpdate`): on `/scene`, every tick, each cable as a line from its
vehicle to its attachment point coloured by its commanded tension (green at the hover
tension, red at T_max, grey with no command); on `/scene/static`, the bodies, each locked to
its frame so it moves with `/tf`: the payload as a box of its size with its attachment
points, each vehicle as a flat box labelled with its slot, the reference pose as a wire box,
and the plan's reference path as a line strip placed where FOLLOW_TRAJ started (the plan is
relative to its start point A). `/scene/static` goes out when a body appears or goes and
every second, so a viewer that joins late or seeks gets the whole scene within a second; an
entity whose inputs are unknown is deleted.

Everything here runs on the recorder's writer thread, never in the control loop: it reads
the dicts the typed recorder methods queued, and encodes with the foxglove-sdk's schemas
(protobuf).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from groundstation.model import PayloadParams

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
STATIC_TOPIC = "/scene/static"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
SCENE_UPDATE = "foxglove.SceneUpdate"
SCHEMAS = {FRAME_TRANSFORMS: FrameTransforms.get_schema(), SCENE_UPDATE: SceneUpdate.get_schema()}
TOPICS = ((TF_TOPIC, FRAME_TRANSFORMS), (SCENE_TOPIC, SCENE_UPDATE), (STATIC_TOPIC, SCENE_UPDATE))

ENU_FRAME = "enu"
NED_FRAME = "ned"
PAYLOAD_FRAME = "payload"
REFERENCE_FRAME = "reference"
PLAN_ID = "plan_path"
STATIC_REPEAT_NS = 1_000_000_000

# ENU ← NED: x_enu = y_ned, y_enu = x_ned, z_enu = −z_ned (180° about (1, 1, 0)/√2).
_NED_IN_ENU = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # x, y, z, w
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
_VEHICLE_SIZE_M = (0.35, 0.35, 0.08)
_ATTACHMENT_DIAMETER_M = 0.04
_CABLE_WIDTH_M = 0.015
_GREY = (0.55, 0.55, 0.55, 1.0)
_PAYLOAD_RGBA = (0.25, 0.45, 0.85, 0.7)
_REFERENCE_RGBA = (1.0, 0.6, 0.0, 1.0)
_PLAN_RGBA = (1.0, 0.85, 0.2, 0.8)
_VEHICLE_RGBA = (
    (0.9, 0.2, 0.2, 1.0),
    (0.2, 0.7, 0.2, 1.0),
    (0.2, 0.4, 0.95, 1.0),
    (0.85, 0.55, 0.1, 1.0),
)


def vehicle_frame(slot: int) -> str:
    return f"vehicle{slot}"


def quaternion_321(euler_rad: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w), body FRD → NED, of 3-2-1 Euler angles [φ, θ, ψ]."""
    hr, hp, hy = (float(a) / 2.0 for a in euler_rad)
    cr, sr, cp, sp = math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """`v` rotated by the unit quaternion `q` (x, y, z, w)."""
    x, y, z, w = q
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + y * tz - z * ty,
        v[1] + w * ty + z * tx - x * tz,
        v[2] + w * tz + x * ty - y * tx,
    )


def tension_rgba(tension_n: float, hover_n: float, max_n: float) -> tuple[float, ...]:
    """Green at (or below) the hover tension, through yellow, red at (or above) T_max."""
    f = min(1.0, max(0.0, (tension_n - hover_n) / (max_n - hover_n)))
    return (min(1.0, 2.0 * f), min(1.0, 2.0 * (1.0 - f)), 0.0, 1.0)


@dataclass(frozen=True)
class SceneModel:
    """What the scene draws besides telemetry: payload size (m, body x/y/z), attachment
    points (body FRD, m), hover and maximum tension (N), and the plan's reference path (NED
    m, relative to the plan's start point A; empty: no path)."""

    size_m: tuple[float, float, float]
    attachments_body_m: tuple[tuple[float, float, float], ...]
    hover_tension_n: float
    tension_max_n: float
    plan_path_m: tuple[tuple[float, float, float], ...] = ()

    @classmethod
    def of(cls, params: PayloadParams, path_ned_m: Sequence[Sequence[float]] = ()) -> SceneModel:
        """From the payload parameters and the plan's positions (any origin: made relative
        to the first)."""
        pts = [tuple(float(c) for c in p) for p in path_ned_m]
        rel = tuple((p[0] - pts[0][0], p[1] - pts[0][1], p[2] - pts[0][2]) for p in pts)
        return cls(
            size_m=tuple(params.size_m),
            attachments_body_m=tuple(tuple(g) for g in params.attachments_body_m),
            hover_tension_n=params.hover_tension_n(),
            tension_max_n=params.tension_max_n,
            plan_path_m=rel,
        )


def _stamp(t: int) -> Timestamp:
    sec, nsec = divmod(t, 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _pose(p: Sequence[float] = (0.0, 0.0, 0.0), q: Sequence[float] = _IDENTITY) -> Pose:
    return Pose(
        position=Vector3(x=p[0], y=p[1], z=p[2]),
        orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def _color(rgba: Sequence[float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: Sequence[float]) -> Point3:
    return Point3(x=p[0], y=p[1], z=p[2])


def _transform(stamp: Timestamp, parent: str, child: str, p, q) -> FrameTransform:
    return FrameTransform(
        timestamp=stamp,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=p[0], y=p[1], z=p[2]),
        rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def _cable_id(slot: int) -> str:
    return f"cable{slot}"


def _deletions(stamp: Timestamp, ids: Sequence[str]) -> list[SceneEntityDeletion]:
    kind = SceneEntityDeletionType.MatchingId
    return [SceneEntityDeletion(timestamp=stamp, type=kind, id=i) for i in ids]


def _known(v: Sequence[float | None] | None) -> bool:
    return v is not None and None not in v


def _box_edges(size: Sequence[float]) -> list[Point3]:
    """The 12 edges of a box centred on its frame's origin, as LINE_LIST point pairs."""
    hx, hy, hz = (s / 2 for s in size)
    corners = [(sx * hx, sy * hy, sz * hz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    pairs = [
        (i, j)
        for i in range(8)
        for j in range(i + 1, 8)
        if sum(a != b for a, b in zip(corners[i], corners[j], strict=True)) == 1
    ]
    return [_point(corners[k]) for pair in pairs for k in pair]


class SceneTracker:
    """Turns one flight's per-tick messages into scene messages (writer thread only).

    Feed it each tick's `vehicle` and `cable_command` messages, and transitions, as they are
    written; the tick's `payload` message (written last) returns the scene messages of that
    tick as (topic, log time, protobuf bytes). Only the frames and the cables change every
    tick; the bodies (locked to their frames) go out when one appears or goes, and every
    second."""

    def __init__(self, model: SceneModel, n_vehicles: int) -> None:
        self.model = model
        self._vehicles: list[list[float | None] | None] = [None] * n_vehicles
        self._tensions: tuple[int, list[float | None]] | None = None  # (utc_ns, T_i)
        self._following = False
        self._plan_ned: list[Point3] | None = None
        self._bodies: list[str] = []  # the frames whose bodies `/scene/static` last drew
        self._static_next_ns = 0
        self._payload_box = CubePrimitive(
            pose=_pose(),
            size=Vector3(x=model.size_m[0], y=model.size_m[1], z=model.size_m[2]),
            color=_color(_PAYLOAD_RGBA),
        )
        d = _ATTACHMENT_DIAMETER_M
        self._attachments = [
            SpherePrimitive(pose=_pose(g), size=Vector3(x=d, y=d, z=d), color=_color(_GREY))
            for g in model.attachments_body_m
        ]
        self._reference_box = LinePrimitive(
            type=LinePrimitiveLineType.LineList,
            pose=_pose(),
            thickness=0.01,
            points=_box_edges(model.size_m),
            color=_color(_REFERENCE_RGBA),
        )

    def vehicle(self, msg: dict[str, Any]) -> None:
        self._vehicles[msg["slot"]] = msg["pos_ned_m"]

    def cable_command(self, t: int, msg: dict[str, Any]) -> None:
        self._tensions = (t, msg["tensions_n"])

    def transition(self, msg: dict[str, Any]) -> None:
        self._following = msg["to_state"] == "FOLLOW_TRAJ"

    def payload(self, t: int, msg: dict[str, Any]) -> list[tuple[str, int, bytes]]:
        """The tick's `/tf` and `/scene` messages, and `/scene/static` when due."""
        stamp = _stamp(t)
        state, ref = msg["state"], msg["reference"]
        pos, euler = state["pos_ned_m"], state["euler_rad"]
        q = quaternion_321(euler) if _known(pos) and _known(euler) else None
        transforms = [_transform(stamp, ENU_FRAME, NED_FRAME, (0.0, 0.0, 0.0), _NED_IN_ENU)]
        bodies: list[str] = []
        if q is not None:
            transforms.append(_transform(stamp, NED_FRAME, PAYLOAD_FRAME, pos, q))
            bodies.append(PAYLOAD_FRAME)
        tensions = self._tensions[1] if self._tensions and self._tensions[0] == t else None
        cables: list[SceneEntity] = []
        drawn: set[int] = set()
        for slot, vpos in enumerate(self._vehicles):
            if not _known(vpos):
                continue
            transforms.append(_transform(stamp, NED_FRAME, vehicle_frame(slot), vpos, _IDENTITY))
            bodies.append(vehicle_frame(slot))
            if q is not None and slot < len(self.model.attachments_body_m):
                tension = tensions[slot] if tensions is not None and slot < len(tensions) else None
                cables.append(self._cable(stamp, slot, vpos, pos, q, tension))
                drawn.add(slot)
        if ref is not None and _known(ref["pos_ned_m"]) and _known(ref["euler_rad"]):
            rq = quaternion_321(ref["euler_rad"])
            transforms.append(_transform(stamp, NED_FRAME, REFERENCE_FRAME, ref["pos_ned_m"], rq))
            bodies.append(REFERENCE_FRAME)
            if self._following and self._plan_ned is None and self.model.plan_path_m:
                self._anchor_plan(ref["pos_ned_m"])
        gone = [_cable_id(k) for k in range(len(self._vehicles)) if k not in drawn]
        out = [
            (TF_TOPIC, t, FrameTransforms(transforms=transforms).encode()),
            (
                SCENE_TOPIC,
                t,
                SceneUpdate(deletions=_deletions(stamp, gone), entities=cables).encode(),
            ),
        ]
        if bodies != self._bodies or t >= self._static_next_ns:
            self._bodies, self._static_next_ns = bodies, t + STATIC_REPEAT_NS
            out.append((STATIC_TOPIC, t, self._static_update(stamp, bodies)))
        return out

    def _cable(self, stamp, slot, vehicle_ned_m, payload_ned_m, q, tension_n) -> SceneEntity:
        """The line from vehicle `slot` to its attachment point on the payload at (p, q)."""
        g = rotate(q, self.model.attachments_body_m[slot])
        attach = (payload_ned_m[0] + g[0], payload_ned_m[1] + g[1], payload_ned_m[2] + g[2])
        m = self.model
        rgba = (
            _GREY
            if tension_n is None
            else tension_rgba(tension_n, m.hover_tension_n, m.tension_max_n)
        )
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            pose=_pose(),
            thickness=_CABLE_WIDTH_M,
            points=[_point(vehicle_ned_m), _point(attach)],
            color=_color(rgba),
        )
        return self._entity(stamp, NED_FRAME, _cable_id(slot), lines=[line])

    def _static_update(self, stamp: Timestamp, bodies: list[str]) -> bytes:
        """The bodies present (each locked to its frame), deletions of the others, and the
        plan's path once placed."""
        everything = [PAYLOAD_FRAME, REFERENCE_FRAME] + [
            vehicle_frame(k) for k in range(len(self._vehicles))
        ]
        entities = [self._body(stamp, b) for b in bodies]
        if self._plan_ned is not None:
            line = LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose(),
                thickness=0.01,
                points=self._plan_ned,
                color=_color(_PLAN_RGBA),
            )
            entities.append(self._entity(stamp, NED_FRAME, PLAN_ID, lines=[line]))
        gone = [b for b in everything if b not in bodies]
        return SceneUpdate(deletions=_deletions(stamp, gone), entities=entities).encode()

    def _body(self, stamp: Timestamp, frame: str) -> SceneEntity:
        if frame == PAYLOAD_FRAME:
            return self._entity(
                stamp, frame, frame, cubes=[self._payload_box], spheres=self._attachments
            )
        if frame == REFERENCE_FRAME:
            return self._entity(stamp, frame, frame, lines=[self._reference_box])
        return self._vehicle_entity(stamp, int(frame.removeprefix("vehicle")))

    def _anchor_plan(self, start_ned_m: Sequence[float]) -> None:
        """Place the plan's path at the reference of the first FOLLOW_TRAJ tick (plan time 0,
        where the plan's start point A was put), and show it now."""
        a = start_ned_m
        self._plan_ned = [
            _point((a[0] + p[0], a[1] + p[1], a[2] + p[2])) for p in self.model.plan_path_m
        ]
        self._static_next_ns = 0

    def _vehicle_entity(self, stamp: Timestamp, slot: int) -> SceneEntity:
        sx, sy, sz = _VEHICLE_SIZE_M
        rgba = _VEHICLE_RGBA[slot % len(_VEHICLE_RGBA)]
        body = CubePrimitive(pose=_pose(), size=Vector3(x=sx, y=sy, z=sz), color=_color(rgba))
        label = TextPrimitive(
            pose=_pose((0.0, 0.0, -0.25)),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color((1.0, 1.0, 1.0, 1.0)),
            text=f"V{slot}",
        )
        return self._entity(
            stamp, vehicle_frame(slot), vehicle_frame(slot), cubes=[body], texts=[label]
        )

    @staticmethod
    def _entity(stamp: Timestamp, frame: str, entity_id: str, **primitives) -> SceneEntity:
        return SceneEntity(
            timestamp=stamp,
            frame_id=frame,
            id=entity_id,
            frame_locked=frame != NED_FRAME,
            **primitives,
        )
