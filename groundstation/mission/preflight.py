"""Preflight: everything that must hold before anything arms, checked in a fixed order.

The first failing check is the reason the take-off is refused; all results are reported.
The live checks are taken from snapshots for up to
:data:`~groundstation.px4.ARMABLE_SETTLE_S`, passing at the first one in which all hold (PX4
with a data-link-loss failsafe says "not armable" until it has heard the ground station).

A recorded flight also needs room for its log: the log directory's filesystem must have
`LOG_BYTES_PER_TICK` × the control rate × (the plan's duration + `FLIGHT_ALLOWANCE_S`) ×
`LOG_SPACE_MARGIN` bytes free, and the recorder must not have failed already.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation import px4
from groundstation.fleet.config import FleetConfig
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.params import compare_fleet
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.planning.planfile import Plan, PlanError

# The largest log bytes per control tick of mock flights of the default script at 50 and
# 100 Hz, four vehicles, with the 3D scene: `benchmarks/log_rate.py LOG...` (the flights'
# commands are in its docstring).
LOG_BYTES_PER_TICK = 1336
FLIGHT_ALLOWANCE_S = 120.0  # take-off, hover and landing, beyond the plan's own duration
LOG_SPACE_MARGIN = 2.0


@dataclass(frozen=True)
class Check:
    """One preflight check: its name, whether it passed, and why (always stated)."""

    name: str
    ok: bool
    reason: str


@dataclass(frozen=True)
class PreflightResult:
    checks: tuple[Check, ...]

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def first_failure(self) -> Check | None:
        return next((c for c in self.checks if not c.ok), None)


def check_plan(plan: Plan, config: FleetConfig) -> Check:
    try:
        plan.check_model(config.model, f"plan {plan.mission_name!r}")
    except PlanError as exc:
        return Check("plan model", False, str(exc))
    return Check("plan model", True, f"plan {plan.mission_name!r} made for the configured model")


def log_bytes_needed(plan: Plan, rate_hz: float) -> int:
    """The bytes a flight of `plan` at `rate_hz` needs for its log, margin included."""
    flight_s = plan.duration_s + FLIGHT_ALLOWANCE_S
    return math.ceil(LOG_BYTES_PER_TICK * rate_hz * flight_s * LOG_SPACE_MARGIN)


def check_log_space(
    log_path: Path, error: BaseException | None, plan: Plan, rate_hz: float
) -> Check:
    """Room for the flight's log on the filesystem of `log_path`'s directory, and a recorder
    that has not failed (`error`)."""
    if error is not None:
        return Check("log space", False, f"flight log {log_path} has failed: {error}")
    log_dir = log_path.parent
    try:
        st = os.statvfs(log_dir)
    except OSError as exc:
        return Check("log space", False, f"{log_dir}: {exc}")
    free, needed = st.f_bavail * st.f_frsize, log_bytes_needed(plan, rate_hz)
    rule = (
        f"{LOG_BYTES_PER_TICK} B/tick × {rate_hz:g} Hz × ({plan.duration_s:.1f} s plan + "
        f"{FLIGHT_ALLOWANCE_S:g} s take-off, hover, landing) × {LOG_SPACE_MARGIN:g}"
    )
    return Check(
        "log space", free >= needed, f"{log_dir}: {free} bytes free, {needed} needed ({rule})"
    )


def check_snapshot(snap: FleetSnapshot, config: FleetConfig) -> list[Check]:
    """Links, one source per system (nobody else claims a fleet system ID on the fleet's
    ports), arming state, health, batteries and the payload estimate from one snapshot."""
    lim = config.limits
    dead = [
        f"vehicle{v.cable} silent {v.heard_age_s:.1f} s" for v in snap.vehicles if not v.link_alive
    ]
    armed = [f"vehicle{v.cable}" for v in snap.vehicles if v.armed]
    unhealthy = [v.not_armable_reason() for v in snap.vehicles if not v.armable]
    low = [
        f"vehicle{v.cable} {100 * v.battery_remaining_frac:.0f} %"
        for v in snap.vehicles
        if not v.battery_remaining_frac > lim.battery_reserve_frac
    ]
    claimed = {v.system_id for v in snap.vehicles} | {config.payload.system_id}
    forged = [f.describe() for f in snap.foreign_sources if claimed & set(f.system_ids)]
    p = snap.payload
    fresh = p.age_s <= lim.payload_stale_s and bool(np.all(np.isfinite(p.state)))
    reserve = f"{100 * lim.battery_reserve_frac:.0f} %"
    return [
        Check("links", not dead, "; ".join(dead) or "all vehicles heard"),
        Check("sources", not forged, "; ".join(forged) or "one source per vehicle"),
        Check(
            "disarmed", not armed, f"already armed: {', '.join(armed)}" if armed else "all disarmed"
        ),
        Check(
            "health",
            not unhealthy,
            f"not armable: {', '.join(unhealthy)}" if unhealthy else "all armable",
        ),
        Check(
            "batteries",
            not low,
            f"below the reserve {reserve}: {', '.join(low)}" if low else f"all above {reserve}",
        ),
        Check(
            "payload estimate",
            fresh,
            f"payload estimate {p.age_s:.2f} s old (limit {lim.payload_stale_s:g} s)",
        ),
    ]


def check_signing(signatures: dict) -> Check:
    """Every link that requires signing answers signed with its key, and only so
    (`signatures` as :meth:`Fleet.signatures` gives them)."""
    bad = []
    for name, (signing, (good, wrong, unsigned)) in signatures.items():
        if not signing.required:
            continue
        if wrong:
            bad.append(
                f"{name} answers signed with another key ({wrong} of "
                f"{good + wrong + unsigned} frames checked)"
            )
        elif unsigned:
            bad.append(
                f"{name} answers unsigned ({unsigned} of {good + unsigned} frames "
                "checked): not provisioned with the key?"
            )
        elif not good:
            bad.append(f"{name}: no frame of it checked yet")
    required = sum(s.required for s, _ in signatures.values())
    if not required:
        return Check("signing", True, f"{len(signatures)} links signed, none required")
    return Check("signing", not bad, "; ".join(bad) or f"{required} links signed with their keys")


async def run_preflight(
    fleet: Fleet, plan: Plan, recorder: FlightRecorder | None = None, rate_hz: float = 50.0
) -> PreflightResult:
    """Plan model, the log's space (with a `recorder`, at `rate_hz`), parameters as in the
    files, then the live state of every vehicle."""
    checks = [check_plan(plan, fleet.config)]
    if recorder is not None:
        checks.append(check_log_space(recorder.path, recorder.error, plan, rate_hz))
    comparisons = await compare_fleet(fleet)
    bad = [c.describe() for c in comparisons if not c.ok]
    checks.append(
        Check(
            "parameters",
            not bad,
            "; ".join(bad) if bad else f"{len(comparisons)} parameters as in the files",
        )
    )
    if signatures := fleet.signatures():  # a fleet file that signs no link checks nothing
        checks.append(check_signing(signatures))
    deadline = fleet.clock.now_s() + px4.ARMABLE_SETTLE_S
    while True:
        snap = fleet.snapshot()
        live = check_snapshot(snap, fleet.config)
        if all(c.ok for c in live) or snap.t_mono_s > deadline:
            return PreflightResult(tuple(checks + live))
        await fleet.clock.sleep(0.1)
