"""The flight recorder: one MCAP file per flight, written from a background thread.

The control loop calls the typed methods (`battery`, `vehicle`, `payload`, …); each one copies
its arguments into a plain dict and puts it on a queue, a few microseconds, never blocking on
the disk. A writer thread serialises to JSON, appends to the MCAP chunk and, every
`flush_interval_s`, closes the chunk, flushes and fsyncs, so a killed ground station loses at
most the last flush interval (plus what is still queued). The same thread builds the 3D
scene from those dicts (:mod:`groundstation.flightlog.scene`) and mirrors every message to a
live Foxglove server when one is given (:mod:`groundstation.flightlog.live`). `close()`
writes the MCAP summary; a file without one (killed writer) is still readable with
:func:`groundstation.flightlog.reader.read_flight`.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import queue
import re
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from groundstation.flightlog import schemas as s
from groundstation.flightlog.live import ChannelSpec, LiveServer
from groundstation.flightlog.scene import SCHEMAS as SCENE_SCHEMAS
from groundstation.flightlog.scene import TOPICS as SCENE_TOPICS
from groundstation.flightlog.scene import SceneModel, SceneTracker, quaternion_321

_STOP = object()
_CHUNK_SIZE_BYTES = 64 * 1024 * 1024  # chunks are closed by the flush timer, not by size
DEFAULT_FLUSH_INTERVAL_S = 0.5  # wall-clock time between the writer's flushes


def _software_version() -> str:
    try:
        return importlib.metadata.version("groundstation")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class FlightMetadata:
    """What the flight was: written once, as the MCAP Metadata record named "flight".

    `vehicle_sysids[slot]` is the MAVLink system id of the vehicle on cable `slot`; its length
    is the number of vehicles the report expects. `parameters` holds anything else worth keeping
    (controller gains, PX4 parameters, mission file), stored as one JSON string.
    """

    mission: str
    controller: str
    plan_hash: str
    vehicle_sysids: tuple[int, ...]
    control_rate_hz: float = 50.0
    software_version: str = field(default_factory=_software_version)
    parameters: Mapping[str, Any] = field(default_factory=dict)

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata map (string to string)."""
        return {
            "mission": self.mission,
            "controller": self.controller,
            "plan_hash": self.plan_hash,
            "vehicle_sysids": ",".join(str(i) for i in self.vehicle_sysids),
            "control_rate_hz": repr(float(self.control_rate_hz)),
            "software_version": self.software_version,
            "parameters": json.dumps(dict(self.parameters), sort_keys=True, default=str),
        }

    @classmethod
    def from_record(cls, record: Mapping[str, str]) -> FlightMetadata:
        """Inverse of :meth:`to_record`; raises KeyError/ValueError on a malformed record."""
        sysids = record["vehicle_sysids"]
        return cls(
            mission=record["mission"],
            controller=record["controller"],
            plan_hash=record["plan_hash"],
            vehicle_sysids=tuple(int(i) for i in sysids.split(",")) if sysids else (),
            control_rate_hz=float(record["control_rate_hz"]),
            software_version=record["software_version"],
            parameters=json.loads(record["parameters"]),
        )


def log_path(log_dir: str | Path, mission: str, controller: str, utc_ns: int) -> Path:
    """`<log_dir>/<UTC time>_<mission>_<controller>.mcap`, e.g. `20250301T101500Z_ab_lqr.mcap`."""
    stamp = datetime.fromtimestamp(utc_ns / 1e9, tz=UTC).strftime("%Y%m%dT%H%M%SZ")

    def clean(name: str) -> str:
        return re.sub(r"[^A-Za-z0-9.-]+", "-", name).strip("-") or "unnamed"

    return Path(log_dir) / f"{stamp}_{clean(mission)}_{clean(controller)}.mcap"


class RecorderError(RuntimeError):
    """The writer thread failed (disk full, file removed…); raised by `close()`."""


def _num(x: float) -> float | None:
    """A JSON number, or null for NaN/inf (JSON has no NaN)."""
    v = float(x)
    return v if math.isfinite(v) else None


def _vec(x: Sequence[float]) -> list[float | None]:
    return [_num(v) for v in x]


def _stamp(utc_ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(utc_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _quaternion_321(euler_rad: Sequence[float]) -> dict[str, float]:
    x, y, z, w = quaternion_321(euler_rad)
    return {"x": x, "y": y, "z": z, "w": w}


def _pose(pos_ned_m: Sequence[float], orientation: dict[str, float]) -> dict[str, Any]:
    x, y, z = (float(v) for v in pos_ned_m)
    return {"position": {"x": x, "y": y, "z": z}, "orientation": orientation}


def _payload_state(x: Sequence[float]) -> dict[str, list[float | None]]:
    v = _vec(x)
    if len(v) != 12:
        raise ValueError(f"payload state must have 12 entries, got {len(v)}")
    return {name: v[3 * i : 3 * i + 3] for i, name in enumerate(s.PAYLOAD_STATE_FIELDS)}


def _json_topics(n_vehicles: int) -> list[tuple[str, str]]:
    """The JSON channels of a flight of `n_vehicles`: (topic, schema name)."""
    per_vehicle = [
        (s.BATTERY_TOPIC, s.BATTERY),
        (s.VEHICLE_STATE_TOPIC, s.VEHICLE_STATE),
        (s.VEHICLE_POSE_TOPIC, s.POSE_IN_FRAME),
    ]
    return [
        (topic.format(slot=slot), schema)
        for slot in range(n_vehicles)
        for topic, schema in per_vehicle
    ] + [
        (s.PAYLOAD_STATE_TOPIC, s.PAYLOAD_STATE),
        (s.PAYLOAD_POSE_TOPIC, s.POSE_IN_FRAME),
        (s.PAYLOAD_REFERENCE_POSE_TOPIC, s.POSE_IN_FRAME),
        (s.CABLE_COMMAND_TOPIC, s.CABLE_COMMAND),
        (s.SETPOINTS_TOPIC, s.SETPOINTS),
        (s.SETPOINT_POSES_TOPIC, s.POSES_IN_FRAME),
        (s.TRANSITION_TOPIC, s.STATE_TRANSITION),
        (s.PLAN_TOPIC, s.FLOWN_PLAN),
        (s.OPERATOR_COMMAND_TOPIC, s.OPERATOR_COMMAND),
        (s.PREFLIGHT_TOPIC, s.PREFLIGHT),
        (s.ALARM_TOPIC, s.ALARM),
        (s.LOG_TOPIC, s.LOG),
    ]


def flight_channels(n_vehicles: int, scene: bool = True) -> list[ChannelSpec]:
    """Every channel a flight log of `n_vehicles` has (with `scene`, the 3D scene's too), in
    the order the recorder registers them. A live server creates them all before it starts
    (:class:`~groundstation.flightlog.live.LiveServer`): a channel created while a Foxglove
    client connects can reach that client advertised but unknown to the server's side of it,
    which then refuses the client's subscription (one channel lost in 2 of 40 connections
    with the test suite running beside; never in 150 on an idle machine)."""
    channels = [
        ChannelSpec(topic, name, "jsonschema", s.schema_bytes(name), "json")
        for topic, name in _json_topics(n_vehicles)
    ]
    if scene:
        channels += [
            ChannelSpec(topic, name, "protobuf", SCENE_SCHEMAS[name].data, "protobuf")
            for topic, name in SCENE_TOPICS
        ]
    return channels


class FlightRecorder:
    """Records one flight to `path` (an MCAP file, created; never overwritten).

    All `utc_ns` arguments are UTC nanoseconds since the Unix epoch (`time.time_ns()`), the
    instant the sample was taken or received. Methods are thread-safe and never block on I/O.
    Use as a context manager or call :meth:`close`.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: FlightMetadata,
        *,
        scene: SceneModel | None = None,
        live: LiveServer | None = None,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        compression: CompressionType = CompressionType.ZSTD,
    ) -> None:
        self.path = Path(path)
        self.metadata = metadata
        self._flush_interval_s = flush_interval_s
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "xb")  # noqa: SIM115 (closed by the writer thread)
        self._writer = Writer(self._file, chunk_size=_CHUNK_SIZE_BYTES, compression=compression)
        self._writer.start(library=f"groundstation {metadata.software_version}")
        n_vehicles = len(metadata.vehicle_sysids)
        channels = flight_channels(n_vehicles, scene=scene is not None)
        schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._live: dict[int, Any] = {}  # channel id → the live server's channel
        for topic, name, schema_encoding, schema_data, message_encoding in channels:
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(name, schema_encoding, schema_data)
            cid = self._writer.register_channel(topic, message_encoding, schema_ids[name])
            self._channel_ids[topic] = cid
            if live is not None:
                self._live[cid] = live.channel(
                    topic, name, schema_encoding, schema_data, message_encoding
                )
        self._scene = None if scene is None else SceneTracker(scene, n_vehicles)
        self._writer.add_metadata(s.FLIGHT_METADATA_NAME, metadata.to_record())
        self._writer.flush()
        os.fsync(self._file.fileno())
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._failed_s = math.nan  # monotonic time of the writer's failure
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="flight-recorder", daemon=True)
        self._thread.start()

    @property
    def error(self) -> BaseException | None:
        """The writer thread's failure, if any (the runner alarms on it); None while healthy."""
        return self._error

    @property
    def failed_s(self) -> float:
        """When the writer failed (`time.monotonic()`), NaN while healthy."""
        return self._failed_s

    # -- the typed API ------------------------------------------------------------------------

    def battery(
        self,
        utc_ns: int,
        slot: int,
        voltage_v: float,
        current_a: float,
        remaining: float | None = None,
    ) -> None:
        """One battery sample of vehicle `slot`: pack voltage (V), discharge current (A, positive
        when discharging), state of charge 0..1 (None/NaN if unknown). Call once per *new* sample
        (MAVSDK battery update), not once per tick with a stale value."""
        v, i = float(voltage_v), float(current_a)
        self._put(
            s.BATTERY_TOPIC.format(slot=slot),
            utc_ns,
            {
                "slot": int(slot),
                "sysid": self.metadata.vehicle_sysids[slot],
                "voltage_v": _num(v),
                "current_a": _num(i),
                "power_w": _num(v * i),
                "remaining": None if remaining is None else _num(remaining),
            },
        )

    def vehicle(
        self,
        utc_ns: int,
        slot: int,
        pos_ned_m: Sequence[float],
        vel_ned_mps: Sequence[float],
        armed: bool,
        flight_mode: str,
        link_alive: bool,
    ) -> None:
        """Telemetry of vehicle `slot`: local NED position (m) and velocity (m/s), armed, PX4
        flight mode name, whether its link is alive. Also written as a foxglove.PoseInFrame."""
        pos = _vec(pos_ned_m)
        self._put(
            s.VEHICLE_STATE_TOPIC.format(slot=slot),
            utc_ns,
            {
                "slot": int(slot),
                "sysid": self.metadata.vehicle_sysids[slot],
                "pos_ned_m": pos,
                "vel_ned_mps": _vec(vel_ned_mps),
                "armed": bool(armed),
                "flight_mode": str(flight_mode),
                "link_alive": bool(link_alive),
            },
        )
        if None not in pos:
            self._put(
                s.VEHICLE_POSE_TOPIC.format(slot=slot),
                utc_ns,
                {"frame_id": s.NED_FRAME, "pose": _pose(pos, _IDENTITY)},
            )

    def payload(
        self, utc_ns: int, state: Sequence[float], reference: Sequence[float] | None
    ) -> None:
        """Payload state estimate and plan reference, each the model's 12-vector
        [p_ned (m), Ω (rad, 3-2-1), v_ned (m/s), ω_body (rad/s)]; `reference` None (or all
        NaN) while no controller runs. Also written as two foxglove.PoseInFrame
        (`/payload/pose`, `/payload/reference_pose`, each only when its pose is known)."""
        x = _payload_state(state)
        r = None if reference is None else _payload_state(reference)
        if r is not None and all(v is None for f in r.values() for v in f):
            r = None
        self._put(s.PAYLOAD_STATE_TOPIC, utc_ns, {"state": x, "reference": r})
        for topic, v in ((s.PAYLOAD_POSE_TOPIC, x), (s.PAYLOAD_REFERENCE_POSE_TOPIC, r)):
            if v is not None and None not in v["pos_ned_m"] and None not in v["euler_rad"]:
                pose = _pose(v["pos_ned_m"], _quaternion_321(v["euler_rad"]))
                self._put(topic, utc_ns, {"frame_id": s.NED_FRAME, "pose": pose})

    def cable_command(
        self, utc_ns: int, tensions_n: Sequence[float], betas_rad: Sequence[float]
    ) -> None:
        """Commanded cable forces this tick: tension T_i (N) and sector angle β_i (rad) of each
        cable, index = vehicle slot."""
        self._put(
            s.CABLE_COMMAND_TOPIC,
            utc_ns,
            {"tensions_n": _vec(tensions_n), "betas_rad": _vec(betas_rad)},
        )

    def setpoints(
        self,
        utc_ns: int,
        pos_ned_m: Sequence[Sequence[float]],
        vel_ned_mps: Sequence[Sequence[float]],
        acc_ned_mps2: Sequence[Sequence[float]],
    ) -> None:
        """Offboard setpoints sent this tick, one row per vehicle slot: NED position (m),
        velocity (m/s), acceleration (m/s²). Also written as a foxglove.PosesInFrame."""
        rows = [
            {
                "slot": slot,
                "pos_ned_m": _vec(p),
                "vel_ned_mps": _vec(v),
                "acc_ned_mps2": _vec(a),
            }
            for slot, (p, v, a) in enumerate(zip(pos_ned_m, vel_ned_mps, acc_ned_mps2, strict=True))
        ]
        self._put(s.SETPOINTS_TOPIC, utc_ns, {"vehicles": rows})
        poses = [_pose(r["pos_ned_m"], _IDENTITY) for r in rows if None not in r["pos_ned_m"]]
        self._put(s.SETPOINT_POSES_TOPIC, utc_ns, {"frame_id": s.NED_FRAME, "poses": poses})

    def state_transition(self, utc_ns: int, from_state: str, to_state: str, reason: str) -> None:
        """Mission state machine transition, e.g. HOVER → FOLLOW_TRAJ (names as the machine's
        states; the report looks for "FOLLOW_TRAJ")."""
        msg = {"from_state": str(from_state), "to_state": str(to_state), "reason": str(reason)}
        self._put(s.TRANSITION_TOPIC, utc_ns, msg)
        self._log(utc_ns, s.LOG_INFO, "mission", f"{from_state} → {to_state}: {reason}")

    def flown_plan(
        self,
        utc_ns: int,
        label: str,
        replanned: bool,
        to: str,
        origin_ned_m: Sequence[float],
        duration_s: float,
        summary: Mapping[str, float],
        first_reference: Sequence[float],
        handover_gap_m: float,
        start_state: Sequence[float] | None,
    ) -> None:
        """The plan FOLLOW starts to fly (the loaded one or a re-plan); 12-entry states."""
        msg = {
            "label": str(label),
            "replanned": bool(replanned),
            "to": str(to),
            "origin_ned_m": _vec(origin_ned_m),
            "duration_s": float(duration_s),
            "summary": {str(k): _num(v) for k, v in summary.items()},
            "first_reference": _payload_state(first_reference),
            "handover_gap_m": _num(handover_gap_m),
            "start_state": _payload_state(start_state) if start_state is not None else None,
        }
        self._put(s.PLAN_TOPIC, utc_ns, msg)
        self._log(utc_ns, s.LOG_INFO, "mission", f"following {label} ({duration_s:.2f} s)")

    def operator_command(self, utc_ns: int, source: str, command: str) -> None:
        """An operator command received from `source` (gamepad, keyboard, script, tui)."""
        self._put(s.OPERATOR_COMMAND_TOPIC, utc_ns, {"source": str(source), "command": command})
        self._log(utc_ns, s.LOG_INFO, "operator", f"{source}: {command}")

    def preflight(self, utc_ns: int, check: str, ok: bool, reason: str) -> None:
        """Result of one preflight check."""
        self._put(s.PREFLIGHT_TOPIC, utc_ns, {"check": check, "ok": bool(ok), "reason": reason})
        level = s.LOG_INFO if ok else s.LOG_ERROR
        self._log(utc_ns, level, "preflight", f"{check}: {'ok' if ok else 'FAILED'} {reason}")

    def alarm(self, utc_ns: int, monitor: str, message: str) -> None:
        """An alarm raised by safety monitor `monitor`."""
        self._put(s.ALARM_TOPIC, utc_ns, {"monitor": str(monitor), "message": str(message)})
        self._log(utc_ns, s.LOG_WARNING, monitor, message)

    def note(self, utc_ns: int, name: str, message: str, ok: bool = True) -> None:
        """A free-text event (an action such as arming and how it went, runner information)
        on the foxglove.Log channel: INFO, or ERROR when not `ok`."""
        self._log(utc_ns, s.LOG_INFO if ok else s.LOG_ERROR, name, message)

    def close(self) -> None:
        """Drain the queue, write the MCAP summary and close the file; raises RecorderError if
        the writer thread failed. Idempotent."""
        if not self._closed:
            self._closed = True
            self._queue.put(_STOP)
            self._thread.join()
        if self._error is not None:
            raise RecorderError(f"{self.path}: flight recorder failed: {self._error}")

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _log(self, utc_ns: int, level: int, name: str, message: str) -> None:
        self._put(
            s.LOG_TOPIC,
            utc_ns,
            {"level": level, "message": message, "name": name, "file": "", "line": 0},
        )

    def _put(self, topic: str, utc_ns: int, msg: dict[str, Any]) -> None:
        if self._closed or self._error is not None:
            return
        t = int(utc_ns)
        msg["timestamp"] = _stamp(t)
        self._queue.put((self._channel_ids[topic], t, msg))

    def _scene_hooks(self) -> dict[int, Any]:
        """Channel id → what the scene tracker does with that channel's messages."""
        tracker, ids = self._scene, self._channel_ids
        if tracker is None:
            return {}
        hooks: dict[int, Any] = {
            ids[s.VEHICLE_STATE_TOPIC.format(slot=slot)]: lambda t, m: tracker.vehicle(m)
            for slot in range(len(self.metadata.vehicle_sysids))
        }
        hooks[ids[s.CABLE_COMMAND_TOPIC]] = tracker.cable_command
        hooks[ids[s.TRANSITION_TOPIC]] = lambda t, m: tracker.transition(m)
        hooks[ids[s.PAYLOAD_STATE_TOPIC]] = tracker.payload
        return hooks

    def _run(self) -> None:
        writer, dumps = self._writer, json.JSONEncoder(separators=(",", ":")).encode
        hooks, live, ids = self._scene_hooks(), self._live, self._channel_ids

        def write(channel_id: int, t: int, data: bytes) -> None:
            writer.add_message(channel_id, t, data, t)
            if channel_id in live:
                live[channel_id].log(data, log_time=t)

        next_flush = time.monotonic() + self._flush_interval_s
        try:
            while True:
                try:
                    item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    channel_id, t, msg = item
                    write(channel_id, t, dumps(msg).encode())
                    hook = hooks.get(channel_id)
                    for topic, t_scene, data in (hook(t, msg) if hook is not None else ()) or ():
                        write(ids[topic], t_scene, data)  # the tick's scene, after its payload
                if time.monotonic() >= next_flush:
                    writer.flush()
                    os.fsync(self._file.fileno())
                    next_flush = time.monotonic() + self._flush_interval_s
            writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        except BaseException as exc:  # reported by close() and .error, never into the loop
            self._failed_s = time.monotonic()
            self._error = exc
        finally:
            try:
                self._file.close()
            except OSError as exc:  # its buffer's last bytes: a full disk refuses them again
                if self._error is None:
                    self._failed_s, self._error = time.monotonic(), exc
