"""Write ULog files (PX4's log format, version 1) for the reader's tests: the header, flag
bits, formats, info and parameters, subscriptions and data messages, as PX4's logger lays
them out (https://docs.px4.io/main/en/dev_log/ulog_file_format.html): a data message leaves
out its format's trailing padding."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
BATTERY_FORMAT = (
    "battery_status:uint64_t timestamp;float voltage_v;float current_a;"
    "float remaining;uint8_t connected;uint8_t[3] _padding0;"
)
STATUS_FORMAT = "vehicle_status:uint64_t timestamp;uint8_t arming_state;uint8_t[7] _padding0;"
OTHER_FORMAT = "cpuload:uint64_t timestamp;float load;uint8_t[4] _padding0;"


def _msg(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


def _keyed(kind: bytes, key: str, value: bytes) -> bytes:
    k = key.encode()
    return _msg(kind, bytes([len(k)]) + k + value)


def ulog_bytes(
    battery: tuple[Sequence[int], Sequence[float], Sequence[float]] | None,
    sysid: int | None = 1,
    arming: Sequence[tuple[int, int]] = (),
    battery_multi_id: int = 0,
    start_us: int = 0,
    dropouts: int = 0,
) -> bytes:
    """A ULog with `battery` = (boot µs, voltage_v, current_a) samples on battery_status
    (None: no such topic, a cpuload topic instead), MAV_SYS_ID `sysid` (None: not logged) and
    vehicle_status samples (boot µs, arming_state)."""
    out = bytearray(MAGIC + bytes([1]) + struct.pack("<Q", start_us))
    out += _msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += _msg(b"F", BATTERY_FORMAT.encode() if battery is not None else OTHER_FORMAT.encode())
    out += _msg(b"F", STATUS_FORMAT.encode())
    out += _keyed(b"I", "char[3] sys_name", b"PX4")
    if sysid is not None:
        out += _keyed(b"P", "int32_t MAV_SYS_ID", struct.pack("<i", sysid))
    out += _keyed(b"P", "float BAT1_CAPACITY", struct.pack("<f", 5000.0))
    name = "battery_status" if battery is not None else "cpuload"
    out += _msg(b"A", bytes([battery_multi_id]) + struct.pack("<H", 0) + name.encode())
    out += _msg(b"A", bytes([0]) + struct.pack("<H", 1) + b"vehicle_status")
    rows: list[tuple[int, bytes]] = []
    if battery is not None:
        t, v, a = battery
        for tk, vk, ak in zip(t, v, a, strict=True):
            body = struct.pack("<HQfffB", 0, int(tk), vk, ak, 0.5, 1)
            rows.append((int(tk), _msg(b"D", body)))
    else:
        rows += [
            (k * 100_000, _msg(b"D", struct.pack("<HQf", 0, k * 100_000, 0.2))) for k in range(20)
        ]
    for tk, state in arming:
        rows.append((int(tk), _msg(b"D", struct.pack("<HQB", 1, int(tk), state))))
    for k, (_, row) in enumerate(sorted(rows, key=lambda r: r[0])):
        out += row
        if dropouts and k == len(rows) // 2:
            out += _msg(b"O", struct.pack("<H", 30))
    return bytes(out)


def write_ulog(path: Path, *args, **kwargs) -> Path:
    path.write_bytes(ulog_bytes(*args, **kwargs))
    return path


def ulog_of_flight(
    utc_ns: np.ndarray,
    voltage_v: np.ndarray,
    current_a: np.ndarray,
    offset_s: float,
    rate: float = 1.0,
    lead_s: float = 5.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples a flight controller would log for these telemetry samples: boot time
    = (UTC − first sample + `lead_s`) × `rate` + `offset_s`… in µs, i.e. a clock booted before
    the log started that runs `rate` times as fast as UTC (a lockstep simulator below real time:
    rate < 1)."""
    rel = (utc_ns - utc_ns[0]) / 1e9 + lead_s
    boot_us = np.round((rel * rate + offset_s) * 1e6).astype(np.int64)
    return boot_us, voltage_v.astype(np.float32), current_a.astype(np.float32)
