"""The flight recorder attached to the runner: every tick record and mission event, logged.

A listener (see :mod:`groundstation.mission.records`) that maps the runner's records onto
the :class:`~groundstation.flightlog.FlightRecorder`'s channels. Battery values are logged
once per new sample, stamped with the sample's own arrival time, not once per tick.
"""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

from groundstation.fleet.config import FleetConfig
from groundstation.flightlog import FlightMetadata, FlightRecorder, log_path
from groundstation.flightlog.live import LiveServer
from groundstation.flightlog.scene import SceneModel
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.planning.planfile import Plan


class FlightLogListener:
    """Writes a flight's records to `recorder` (the caller closes the recorder)."""

    def __init__(self, recorder: FlightRecorder) -> None:
        self._rec = recorder
        self._battery_sample_s: dict[int, float] = {}

    def __call__(self, record: TickRecord | MissionEvent) -> None:
        if isinstance(record, TickRecord):
            self._tick(record)
        else:
            self._event(record)

    def _tick(self, r: TickRecord) -> None:
        rec, snap = self._rec, r.snapshot
        utc = snap.t_utc_ns
        for slot, v in enumerate(snap.vehicles):
            rec.vehicle(utc, slot, v.pos_ned_m, v.vel_ned_mps, v.armed, v.flight_mode, v.link_alive)
            if math.isfinite(v.battery_age_s):
                sample_s = snap.t_mono_s - v.battery_age_s
                if abs(sample_s - self._battery_sample_s.get(slot, -math.inf)) > 1e-6:
                    self._battery_sample_s[slot] = sample_s
                    rec.battery(
                        utc - int(v.battery_age_s * 1e9),
                        slot,
                        v.battery_voltage_v,
                        v.battery_current_a,
                        v.battery_remaining_frac,
                    )
        if r.command is not None:
            rec.cable_command(utc, r.command.tensions_n, r.command.betas_rad)
        if r.setpoints is not None:
            sp = r.setpoints
            rec.setpoints(utc, sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2)
        reference = r.command.x_ref if r.command is not None else None
        rec.payload(utc, snap.payload.state, reference)  # last: it completes the tick's scene

    def _event(self, e: MissionEvent) -> None:
        rec, utc = self._rec, e.t_utc_ns
        out = e.outcome
        if e.kind is EventKind.TRANSITION and out is not None:
            rec.state_transition(utc, out.before.value, out.after.value, out.reason or e.text)
        elif e.kind is EventKind.COMMAND and out is not None:
            verdict = out.verdict.value + (f": {out.reason}" if out.reason else "")
            rec.operator_command(utc, e.source, f"{out.event.label} ({verdict})")
        elif e.kind is EventKind.ALARM:
            rec.alarm(utc, out.event.label if out is not None else e.source, e.text)
        elif e.kind is EventKind.PLAN and e.plan is not None:
            f = e.plan
            rec.flown_plan(
                utc,
                f.label,
                f.replanned,
                f.to,
                f.origin_ned_m,
                f.duration_s,
                dict(f.summary),
                f.first_reference_ned,
                f.handover_gap_m,
                f.start_state_ned,
            )
        elif e.kind is EventKind.PREFLIGHT:
            check, _, reason = e.text.partition(":")
            rec.preflight(utc, check.strip(), e.ok, reason.strip())
        else:
            rec.note(utc, e.kind.value, e.text, e.ok)


def open_flight_log(
    log_dir: str | Path,
    plan: Plan,
    plan_path: str | Path,
    controller: str,
    fleet: FleetConfig,
    rate_hz: float,
    live: LiveServer | None = None,
) -> tuple[FlightRecorder, FlightLogListener]:
    """A new `logs/<UTC time>_<plan file stem>_<controller>.mcap` (named after the plan file,
    never after a field inside it) with the plan's 3D scene, and the listener that fills it;
    with `live`, every message also goes to that server. The metadata says which fleet flew
    (system IDs, frames, whether the payload was virtual, so the report knows the vehicles
    carried no load)."""
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    meta = FlightMetadata(
        mission=plan.mission_name,
        controller=controller,
        plan_hash=hashlib.sha256(Path(plan_path).read_bytes()).hexdigest(),
        vehicle_sysids=tuple(v.system_id for v in fleet.vehicles),
        control_rate_hz=rate_hz,
        parameters={
            "plan_file": str(plan_path),
            "payload": plan.params.to_dict(),
            "model_hash": plan.model_hash,
            "fleet_file": fleet.source,
            "payload_virtual": fleet.payload.virtual,
            "frame_origins": fleet.frames.origins,
            # the fleet file's vehicle names by slot (`report --ulog NAME=PATH`)
            "vehicle_names": [v.name for v in fleet.vehicles],
        },
    )
    scene = SceneModel.of(plan.params, plan.trajectory.x[:, 0:3])
    recorder = FlightRecorder(
        log_path(
            log_dir, Path(plan_path).name.removesuffix(".plan.json"), controller, time.time_ns()
        ),
        meta,
        scene=scene,
        live=live,
    )
    return recorder, FlightLogListener(recorder)
