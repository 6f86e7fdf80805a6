"""`groundstation report LOG --ulog [NAME=]PATH … | --ulog-dir DIR`: Table 5 from the vehicles'
own PX4 logs, beside the one from the MCAP's battery telemetry.

Which ULog is whose:

- `--ulog NAME=PATH`: NAME is a vehicle of the flight, as the fleet file names it (the log's
  metadata keeps the names); the ULog's MAV_SYS_ID must be that vehicle's system id.
- `--ulog PATH`: matched to the vehicle whose system id is the ULog's MAV_SYS_ID.
- `--ulog-dir DIR`: every `*.ulg` below DIR (an SD card's `log/`, a SITL run folder), matched
  by MAV_SYS_ID; where a vehicle has several (one per boot), the one whose battery current
  matches the flight's best (the highest cross-correlation) is taken.

Every vehicle of the flight needs its ULog. Each is aligned to the MCAP's clock by its battery
current (:mod:`groundstation.report.ulog_align`), its samples replace the telemetry's, and the
same analysis runs: same segment, grid and figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from groundstation.flightlog.reader import FlightLog
from groundstation.flightlog.ulog import UlogBattery, UlogError, read_ulog_battery
from groundstation.report.energy import EnergyReport, ReportError, analyse
from groundstation.report.ulog_align import Alignment, AlignmentError, align, aligned_series

MAX_ULOG_FILES = 200
SOURCE_ULOG = "PX4 ULogs"
SOURCE_TELEMETRY = "MCAP telemetry"


@dataclass(frozen=True)
class UlogSource:
    """One vehicle's ULog, as the report used it."""

    slot: int
    label: str
    battery: UlogBattery
    alignment: Alignment

    def describe(self) -> str:
        b, a = self.battery, self.alignment
        return (
            f"{self.label}: {b.path} ({b.boot_us.size} samples at {b.rate_hz:.1f} Hz, "
            f"aligned by battery current: correlation {a.correlation:.3f}, "
            f"{a.anchors_boot_us.size} anchors, {a.utc_per_boot_s:.6f} UTC s per boot s, "
            f"residual {a.residual_a:.3f} A)"
        )

    def as_json(self) -> dict:
        b, a = self.battery, self.alignment
        return {
            "slot": self.slot,
            "vehicle": self.label,
            "file": str(b.path),
            "system_id": b.system_id,
            "samples": int(b.boot_us.size),
            "rate_hz": b.rate_hz,
            "offset_utc_minus_boot_s": a.coarse_offset_ns / 1e9,
            "correlation": a.correlation,
            "anchors": int(a.anchors_boot_us.size),
            "clock_drift_ms": a.drift_ms,
            "utc_per_boot_s": a.utc_per_boot_s,
            "residual_a": a.residual_a,
            "dropouts": b.dropouts,
        }


def parse_ulog_arg(text: str) -> tuple[str | None, Path]:
    """`NAME=PATH` or `PATH` (a path holding '=' may be given as `./PATH`)."""
    name, sep, path = text.partition("=")
    if sep and name and "/" not in name:
        return name, Path(path)
    return None, Path(text)


def _vehicles(log: FlightLog) -> tuple[list[int], list[str] | None]:
    """System ids by slot, and the fleet's vehicle names by slot (None if the log has none)."""
    meta = log.metadata
    if meta is None or not meta.vehicle_sysids:
        raise ReportError(
            f"{log.path}: no flight metadata with the vehicles' system ids: cannot tell "
            "which ULog is whose"
        )
    names = meta.parameters.get("vehicle_names")
    ok = isinstance(names, list) and len(names) == len(meta.vehicle_sysids)
    return list(meta.vehicle_sysids), [str(n) for n in names] if ok else None


def _label(slot: int, sysid: int, names: list[str] | None) -> str:
    where = f"slot {slot}, sysid {sysid}"
    return f"{names[slot]} ({where})" if names else f"slot {slot} (sysid {sysid})"


def find_ulogs(directory: Path) -> list[Path]:
    """Every `*.ulg` below `directory` (sorted), or ReportError."""
    if not directory.is_dir():
        raise ReportError(f"--ulog-dir {directory}: not a directory")
    found = sorted(p for p in directory.rglob("*.ulg") if p.is_file())
    if not found:
        raise ReportError(f"--ulog-dir {directory}: no *.ulg file below it")
    if len(found) > MAX_ULOG_FILES:
        raise ReportError(
            f"--ulog-dir {directory}: {len(found)} ULog files, more than the "
            f"{MAX_ULOG_FILES} searched; name the flight's with --ulog"
        )
    return found


def match_ulogs(
    log: FlightLog, given: Sequence[tuple[str | None, Path]], directory: Path | None
) -> list[UlogSource]:
    """Each vehicle's ULog, read and aligned (see the module docstring); UlogError,
    AlignmentError or ReportError name the file, the vehicle and what is wrong."""
    sysids, names = _vehicles(log)
    chosen: dict[int, UlogSource] = {}
    for name, path in given:
        battery = read_ulog_battery(path)
        if name is not None:
            if names is None:
                raise ReportError(
                    f"--ulog {name}={path}: {log.path} names no vehicles (a log written "
                    "before the fleet's names were kept): give --ulog PATH, matched by its "
                    "MAV_SYS_ID"
                )
            if name not in names:
                raise ReportError(
                    f"--ulog {name}={path}: no vehicle {name!r} in {log.path}; its vehicles: "
                    f"{', '.join(names)}"
                )
            slot = names.index(name)
            if battery.system_id is not None and battery.system_id != sysids[slot]:
                raise ReportError(
                    f"--ulog {name}={path}: the ULog's MAV_SYS_ID is {battery.system_id}, "
                    f"vehicle {name} flew as system id {sysids[slot]}"
                )
        else:
            slot = _slot_of(battery, sysids, log, f"--ulog {path}")
        if slot in chosen:
            raise ReportError(
                f"--ulog {path}: a second ULog for {_label(slot, sysids[slot], names)} "
                f"(the first: {chosen[slot].battery.path})"
            )
        label = _label(slot, sysids[slot], names)
        chosen[slot] = UlogSource(
            slot, label, battery, align(battery, log.batteries.get(slot), label)
        )
    if directory is not None:
        candidates: dict[int, list[UlogBattery]] = {}
        for path in find_ulogs(directory):
            battery = read_ulog_battery(path)
            if battery.system_id in sysids:
                candidates.setdefault(sysids.index(battery.system_id), []).append(battery)
        for slot, batteries in candidates.items():
            if slot in chosen:
                continue
            label = _label(slot, sysids[slot], names)
            best, errors = None, []
            for battery in batteries:
                try:
                    a = align(battery, log.batteries.get(slot), label)
                except AlignmentError as exc:
                    errors.append(str(exc))
                    continue
                if best is None or a.correlation > best.alignment.correlation:
                    best = UlogSource(slot, label, battery, a)
            if best is None:
                raise AlignmentError(
                    f"--ulog-dir {directory}: no ULog of {label} matches the flight: "
                    + "; ".join(errors)
                )
            chosen[slot] = best
    missing = [_label(k, sid, names) for k, sid in enumerate(sysids) if k not in chosen]
    if missing:
        where = f" below {directory}" if directory is not None else ""
        raise ReportError(
            f"{log.path}: no ULog{where} for {', '.join(missing)}; every vehicle of the flight "
            "needs its own (matched by MAV_SYS_ID, or given as --ulog NAME=PATH)"
        )
    return [chosen[k] for k in sorted(chosen)]


def _slot_of(battery: UlogBattery, sysids: list[int], log: FlightLog, flag: str) -> int:
    if battery.system_id is None:
        raise UlogError(
            f"{battery.path}: the ULog holds no MAV_SYS_ID parameter; name its vehicle: "
            f"{flag.split()[0]} NAME={battery.path}"
        )
    if battery.system_id not in sysids:
        raise ReportError(
            f"{flag}: the ULog's MAV_SYS_ID {battery.system_id} is none of the flight's "
            f"vehicles (system ids {', '.join(map(str, sysids))} in {log.path})"
        )
    return sysids.index(battery.system_id)


def ulog_reports(
    log: FlightLog, sources: Sequence[UlogSource], whole_flight: bool, grid_dt_s: float
) -> list[EnergyReport]:
    """[the report from the ULogs, the report from the MCAP's telemetry]; the second is
    left out, with a note on the first, where the telemetry cannot give one (a radio that
    dropped a vehicle's battery samples over the segment)."""
    batteries = {s.slot: aligned_series(s.battery, s.alignment) for s in sources}
    from_ulogs = analyse(replace(log, batteries=batteries), whole_flight, grid_dt_s)
    notes = ["battery from the vehicles' ULogs: " + "; ".join(s.describe() for s in sources)]
    seg = from_ulogs.figures.segment
    try:
        from_telemetry = analyse(log, whole_flight, grid_dt_s)
    except ReportError as exc:
        notes.append(f"no report from the MCAP's telemetry to set beside it: {exc}")
        return [_sourced(from_ulogs, SOURCE_ULOG, notes)]
    if from_telemetry.power_measured and from_ulogs.power_measured:
        short = from_ulogs.figures.duration_s
        gap = from_telemetry.figures.duration_s - short
        if gap > 0.5:
            notes.append(
                f"the ULogs cover {short:.2f} s of {seg}, {gap:.2f} s less than the "
                "telemetry (a ULog cut short?)"
            )
    return [
        _sourced(from_ulogs, SOURCE_ULOG, notes),
        _sourced(from_telemetry, SOURCE_TELEMETRY, []),
    ]


def _sourced(r: EnergyReport, source: str, notes: list[str]) -> EnergyReport:
    return replace(r, source=source, notes=(*notes, *r.notes))
