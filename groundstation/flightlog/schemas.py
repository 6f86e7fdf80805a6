"""Topics and JSON schemas of a flight log.

Every channel is JSON-encoded (`message_encoding="json"`) with a JSON Schema
(`schema_encoding="jsonschema"`). Where Foxglove has a well-known schema (poses, logs) the
channel uses it under its Foxglove name, so Foxglove's 3D and Log panels understand the file;
the rest are `multilift.*` schemas written here. Every message carries a Foxglove-style
`timestamp` {sec, nsec} (UTC) equal to the MCAP log time.
"""

from __future__ import annotations

import json
from typing import Any

NED_FRAME = "ned"  # frame_id of every pose: PX4 local NED, metres

BATTERY_TOPIC = "/vehicle/{slot}/battery"
VEHICLE_STATE_TOPIC = "/vehicle/{slot}/state"
VEHICLE_POSE_TOPIC = "/vehicle/{slot}/pose"
PAYLOAD_STATE_TOPIC = "/payload/state"
PAYLOAD_POSE_TOPIC = "/payload/pose"
PAYLOAD_REFERENCE_POSE_TOPIC = "/payload/reference_pose"
CABLE_COMMAND_TOPIC = "/control/cable_command"
SETPOINTS_TOPIC = "/control/setpoints"
SETPOINT_POSES_TOPIC = "/control/setpoint_poses"
TRANSITION_TOPIC = "/mission/transition"
PLAN_TOPIC = "/mission/plan"
OPERATOR_COMMAND_TOPIC = "/operator/command"
PREFLIGHT_TOPIC = "/preflight"
ALARM_TOPIC = "/monitor/alarm"
LOG_TOPIC = "/log"

FLIGHT_METADATA_NAME = "flight"  # name of the MCAP Metadata record

# Schema names (the key the reader dispatches on).
BATTERY = "multilift.Battery"
VEHICLE_STATE = "multilift.VehicleState"
PAYLOAD_STATE = "multilift.PayloadState"
CABLE_COMMAND = "multilift.CableCommand"
SETPOINTS = "multilift.Setpoints"
STATE_TRANSITION = "multilift.StateTransition"
FLOWN_PLAN = "multilift.FlownPlan"
OPERATOR_COMMAND = "multilift.OperatorCommand"
PREFLIGHT = "multilift.PreflightResult"
ALARM = "multilift.Alarm"
POSE_IN_FRAME = "foxglove.PoseInFrame"
POSES_IN_FRAME = "foxglove.PosesInFrame"
LOG = "foxglove.Log"

# foxglove.Log levels
LOG_INFO = 2
LOG_WARNING = 3
LOG_ERROR = 4

# Payload state layout, as groundstation.model.STATE_NAMES: [p_ned, Ω, v_ned, ω_body].
PAYLOAD_STATE_FIELDS = ("pos_ned_m", "euler_rad", "vel_ned_mps", "rates_body_radps")

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "description": "UTC time of the sample",
}
_NUM_OR_NULL = {"type": ["number", "null"]}
# A measured or commanded 3-vector; an entry is null where the value was NaN/inf (not known).
_VEC3 = {"type": "array", "items": _NUM_OR_NULL, "minItems": 3, "maxItems": 3}
_FOX_VECTOR3 = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {c: {"type": "number"} for c in "xyz"},
    "required": ["x", "y", "z"],
}
_FOX_QUATERNION = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {c: {"type": "number"} for c in "xyzw"},
    "required": ["x", "y", "z", "w"],
}
_FOX_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _FOX_VECTOR3, "orientation": _FOX_QUATERNION},
    "required": ["position", "orientation"],
}
_PAYLOAD_STATE_OBJ = {
    "type": "object",
    "description": "payload state: NED position, 3-2-1 Euler angles, NED velocity, body rates; "
    "an entry is null where the estimate has no value (before the first ODOMETRY)",
    "properties": {f: _VEC3 for f in PAYLOAD_STATE_FIELDS},
    "required": list(PAYLOAD_STATE_FIELDS),
}
_PAYLOAD_REFERENCE = {
    **_PAYLOAD_STATE_OBJ,
    "type": ["object", "null"],
    "description": "the controller's reference state, as `state`; null while no controller "
    "runs (GROUND, TAKE_OFF, LANDING, SAFETY)",
}


def _obj(name: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": name,
        "description": description,
        "type": "object",
        "properties": {"timestamp": _TIME, **properties},
        "required": ["timestamp", *properties],
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    BATTERY: _obj(
        BATTERY,
        "one battery sample of one vehicle; power_w = voltage_v * current_a",
        {
            "slot": {"type": "integer", "description": "vehicle slot 0..n-1 (cable index)"},
            "sysid": {"type": "integer", "description": "MAVLink system id"},
            "voltage_v": {**_NUM_OR_NULL, "description": "pack voltage, null if not reported"},
            "current_a": {
                **_NUM_OR_NULL,
                "description": "discharge current, positive; null if not reported",
            },
            "power_w": {**_NUM_OR_NULL, "description": "null if voltage or current is"},
            "remaining": {**_NUM_OR_NULL, "description": "state of charge 0..1, null if unknown"},
        },
    ),
    VEHICLE_STATE: _obj(
        VEHICLE_STATE,
        "telemetry of one vehicle",
        {
            "slot": {"type": "integer"},
            "sysid": {"type": "integer"},
            "pos_ned_m": {**_VEC3, "description": "entries null before the first position"},
            "vel_ned_mps": {**_VEC3, "description": "entries null before the first velocity"},
            "armed": {"type": "boolean"},
            "flight_mode": {"type": "string", "description": "PX4 flight mode name"},
            "link_alive": {"type": "boolean"},
        },
    ),
    PAYLOAD_STATE: _obj(
        PAYLOAD_STATE,
        "payload state estimate and the plan's reference at the same instant",
        {"state": _PAYLOAD_STATE_OBJ, "reference": _PAYLOAD_REFERENCE},
    ),
    CABLE_COMMAND: _obj(
        CABLE_COMMAND,
        "commanded cable forces u = [T_i, beta_i], index = vehicle slot",
        {
            "tensions_n": {
                "type": "array",
                "items": _NUM_OR_NULL,
                "description": "null where the controller's value was not finite (an alarm)",
            },
            "betas_rad": {
                "type": "array",
                "items": _NUM_OR_NULL,
                "description": "null where the controller's value was not finite (an alarm)",
            },
        },
    ),
    SETPOINTS: _obj(
        SETPOINTS,
        "offboard setpoints sent to the vehicles this tick, NED; an entry is null where a "
        "non-finite value was sent",
        {
            "vehicles": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "slot": {"type": "integer"},
                        "pos_ned_m": _VEC3,
                        "vel_ned_mps": _VEC3,
                        "acc_ned_mps2": _VEC3,
                    },
                    "required": ["slot", "pos_ned_m", "vel_ned_mps", "acc_ned_mps2"],
                },
            }
        },
    ),
    STATE_TRANSITION: _obj(
        STATE_TRANSITION,
        "mission state machine transition",
        {
            "from_state": {"type": "string"},
            "to_state": {"type": "string"},
            "reason": {"type": "string"},
        },
    ),
    FLOWN_PLAN: _obj(
        FLOWN_PLAN,
        "a plan FOLLOW started to fly: the loaded plan or a re-plan made in the air, its "
        "mission frame placed at origin_ned_m",
        {
            "label": {"type": "string", "description": "'plan NAME' or 're-plan to WAYPOINT'"},
            "replanned": {"type": "boolean"},
            "to": {"type": "string", "description": "the waypoint it ends at rest on"},
            "origin_ned_m": _VEC3,
            "duration_s": {"type": "number"},
            "summary": {
                "type": "object",
                "additionalProperties": _NUM_OR_NULL,
                "description": "the plan's figures (max_tilt_deg, tension_min_n, cost_n2, …)",
            },
            "first_reference": {
                **_PAYLOAD_STATE_OBJ,
                "description": "the plan's first state, placed at the origin",
            },
            "handover_gap_m": {
                **_NUM_OR_NULL,
                "description": "payload position to first reference when FOLLOW took over",
            },
            "start_state": {
                **_PAYLOAD_STATE_OBJ,
                "type": ["object", "null"],
                "description": "a re-plan's measured payload state it was planned from; null "
                "for the loaded plan",
            },
        },
    ),
    OPERATOR_COMMAND: _obj(
        OPERATOR_COMMAND,
        "operator command received",
        {"source": {"type": "string"}, "command": {"type": "string"}},
    ),
    PREFLIGHT: _obj(
        PREFLIGHT,
        "result of one preflight check",
        {"check": {"type": "string"}, "ok": {"type": "boolean"}, "reason": {"type": "string"}},
    ),
    ALARM: _obj(
        ALARM,
        "alarm raised by a safety monitor",
        {"monitor": {"type": "string"}, "message": {"type": "string"}},
    ),
    POSE_IN_FRAME: _obj(
        POSE_IN_FRAME,
        "A timestamped pose for an object or reference frame in 3D space",
        {"frame_id": {"type": "string"}, "pose": _FOX_POSE},
    ),
    POSES_IN_FRAME: _obj(
        POSES_IN_FRAME,
        "An array of timestamped poses for an object or reference frame in 3D space",
        {"frame_id": {"type": "string"}, "poses": {"type": "array", "items": _FOX_POSE}},
    ),
    LOG: _obj(
        LOG,
        "A log message",
        {
            "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    ),
}


def schema_bytes(name: str) -> bytes:
    """The JSON Schema of `name`, encoded for an MCAP Schema record."""
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()
