"""Read a vehicle's own PX4 log (ULog) for what the energy report needs: its battery samples.

PX4 writes a ULog on every flight controller (and in SITL, in each instance's working folder:
`px4-I/log/<date>/<time>.ulg`). The `battery_status` topic carries `voltage_v` and
`current_a` at the rate the logger was told (every sample with `firmware_params/
logger_topics.txt`; PX4's default profile keeps one each 200 ms). Timestamps are PX4's boot
time in µs; :mod:`groundstation.report.ulog_align` ties them to the flight log's UTC.

:func:`read_ulog_battery` raises :class:`UlogError`, naming the file and what is wrong, for a
missing, unreadable, non-ULog, damaged (pyulog found corrupt data) file, or one without
usable `battery_status` samples. A file cut short (a PX4 killed or a power loss mid-write) is
read up to its last complete message; whether that covers the flight is the report's call.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyulog import ULog

BATTERY_TOPIC = "battery_status"
STATUS_TOPIC = "vehicle_status"
ULOG_MAGIC = b"ULog\x01\x12\x35"
# Larger ULogs than this are refused before parsing (a day's SITL log is ~15 MB per flight).
MAX_ULOG_BYTES = 2 * 1024**3


class UlogError(ValueError):
    """The file is not a usable ULog for the report; the message names the file and field."""


@dataclass(frozen=True)
class UlogBattery:
    """One vehicle's battery samples from its ULog, in boot-time order."""

    path: Path
    system_id: int | None  # MAV_SYS_ID from the log's parameters (None if not logged)
    boot_us: np.ndarray  # int64, PX4 boot time
    voltage_v: np.ndarray
    current_a: np.ndarray
    instance: int  # battery_status multi-instance read (the first one with samples)
    armed_boot_us: tuple[int, ...] = ()  # each arming (vehicle_status.arming_state → 2)
    disarmed_boot_us: tuple[int, ...] = ()
    dropouts: int = 0  # logger dropouts PX4 recorded (its buffer overflowed)
    log_start_boot_us: int = 0
    log_end_boot_us: int = 0

    @property
    def power_w(self) -> np.ndarray:
        return self.voltage_v * self.current_a

    @property
    def rate_hz(self) -> float:
        """Median sample rate of battery_status in the log."""
        if self.boot_us.size < 2:
            return 0.0
        return float(1e6 / np.median(np.diff(self.boot_us)))


def read_ulog_battery(path: str | Path) -> UlogBattery:
    """The battery samples of the ULog at `path` (see the module docstring)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(len(ULOG_MAGIC))
    except OSError as exc:
        raise UlogError(f"{path}: cannot read: {exc.strerror}") from exc
    if not path.is_file():
        raise UlogError(f"{path}: not a file")
    if head != ULOG_MAGIC:
        raise UlogError(f"{path}: not a ULog file (bad magic, expected PX4's 'ULog' header)")
    if size > MAX_ULOG_BYTES:
        raise UlogError(f"{path}: {size} bytes, larger than the {MAX_ULOG_BYTES} read")
    chatter = io.StringIO()  # pyulog prints its warnings; the report's stdout may be JSON
    try:
        with contextlib.redirect_stdout(chatter):
            ulog = ULog(str(path), [BATTERY_TOPIC, STATUS_TOPIC], disable_str_exceptions=True)
    except Exception as exc:  # pyulog's and struct's errors alike, on hostile bytes
        raise UlogError(
            f"{path}: not a readable ULog ({type(exc).__name__}: {str(exc)[:120]})"
        ) from exc
    if ulog.file_corruption:
        said = " ".join(chatter.getvalue().split())[:160]
        raise UlogError(
            f"{path}: damaged ULog (pyulog found corrupt data{': ' + said if said else ''}); "
            "its samples cannot be trusted"
        )
    return _battery(path, ulog)


def _battery(path: Path, ulog: ULog) -> UlogBattery:
    series = sorted(
        (d for d in ulog.data_list if d.name == BATTERY_TOPIC), key=lambda d: d.multi_id
    )
    if not series:
        raise UlogError(
            f"{path}: no {BATTERY_TOPIC} samples (topic not logged: PX4's logger needs it in "
            "its profile or in etc/logging/logger_topics.txt)"
        )
    data = series[0]
    for field in ("timestamp", "voltage_v", "current_a"):
        if field not in data.data:
            raise UlogError(f"{path}: {BATTERY_TOPIC} has no field {field!r}")
    t = np.asarray(data.data["timestamp"], dtype=np.int64)
    v = np.asarray(data.data["voltage_v"], dtype=float)
    i = np.asarray(data.data["current_a"], dtype=float)
    order = np.argsort(t, kind="stable")
    t, v, i = t[order], v[order], i[order]
    keep = np.concatenate([[True], np.diff(t) > 0])  # one sample per instant
    t, v, i = t[keep], v[keep], i[keep]
    finite = np.isfinite(v) & np.isfinite(i) & (v > 0)
    if not finite.any():
        raise UlogError(
            f"{path}: {BATTERY_TOPIC}.voltage_v is never a positive finite value "
            f"({t.size} samples): no battery connected"
        )
    t, v, i = t[finite], v[finite], i[finite]
    sysid = ulog.initial_parameters.get("MAV_SYS_ID")
    armed, disarmed = _arming(ulog)
    return UlogBattery(
        path=path,
        system_id=int(sysid) if sysid is not None else None,
        boot_us=t,
        voltage_v=v,
        current_a=i,
        instance=int(data.multi_id),
        armed_boot_us=armed,
        disarmed_boot_us=disarmed,
        dropouts=len(ulog.dropouts),
        log_start_boot_us=int(ulog.start_timestamp),
        log_end_boot_us=int(ulog.last_timestamp),
    )


def _arming(ulog: ULog) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Boot times at which vehicle_status.arming_state became armed (2) and left it."""
    status = next((d for d in ulog.data_list if d.name == STATUS_TOPIC), None)
    if status is None or "arming_state" not in status.data:
        return (), ()
    t = np.asarray(status.data["timestamp"], dtype=np.int64)
    armed = np.asarray(status.data["arming_state"]) == 2
    change = np.flatnonzero(np.diff(armed.astype(np.int8)))
    ups = tuple(int(t[k + 1]) for k in change if armed[k + 1])
    downs = tuple(int(t[k + 1]) for k in change if not armed[k + 1])
    return ups, downs
