"""A flown response test as JSON: what was flown and measured, and the figures once known.

:func:`load_records` trusts nothing of the file: the tests are checked as the flags are (to
the widest limits the flags allow), the series must be of one length, finite (the measured
one may hold gaps, NaN), on an increasing time from 0 within the test's duration; anything
else is a ValueError naming the file, the record and what is wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from groundstation.response.flight import AxisRecord
from groundstation.response.signals import AXES, AxisTest, SignalLimits
from groundstation.tomlfile import is_finite_number, read_bytes

MAX_RECORD_BYTES = 64_000_000
MIN_SAMPLES = 20
# the widest limits the flags allow (a record flown with raised --max-* is still read)
WIDEST_LIMITS = SignalLimits(5.0, 0.5, 3.0, 10.0, 10.0)


def save_records(
    path: str | Path, measured_on: str, records: list[AxisRecord], results: list | None = None
) -> None:
    """Write `records` (and the figures, dataclasses, if given) to `path`."""
    doc = {
        "measured_on": measured_on,
        "records": [
            {
                "test": asdict(r.test),
                "t_s": r.t_s.tolist(),
                "setpoint_m": r.setpoint_m.tolist(),
                "measured_m": r.measured_m.tolist(),
            }
            for r in records
        ],
    }
    if results is not None:
        doc["results"] = [asdict(r) for r in results]
    Path(path).write_text(json.dumps(doc))


def load_records(path: str | Path) -> tuple[str, list[AxisRecord]]:
    """(where it was measured, the records) of a file :func:`save_records` wrote; ValueError
    naming the file and what is wrong if it is not one."""
    data = read_bytes(path, "response record", ValueError, MAX_RECORD_BYTES)
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not JSON ({exc}); not a response record") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
        raise ValueError(f"{path}: needs an object with a list 'records'")
    measured_on = doc.get("measured_on", "")
    if not isinstance(measured_on, str) or not measured_on.isprintable():
        raise ValueError(f"{path}: measured_on must be text")
    rows = doc["records"]
    if not 1 <= len(rows) <= len(AXES):
        raise ValueError(f"{path}: records: allowed 1 to {len(AXES)}, has {len(rows)}")
    records = [_record(row, f"{path}: records[{k}]") for k, row in enumerate(rows)]
    axes = [r.test.axis for r in records]
    if len(set(axes)) != len(axes):
        raise ValueError(f"{path}: an axis recorded twice ({', '.join(axes)})")
    return measured_on, records


def _record(row, where: str) -> AxisRecord:
    if not isinstance(row, dict) or set(row) != {"test", "t_s", "setpoint_m", "measured_m"}:
        raise ValueError(f"{where}: needs exactly test, t_s, setpoint_m, measured_m")
    test = _test(row["test"], f"{where}.test")
    series = {}
    for name in ("t_s", "setpoint_m", "measured_m"):
        values = row[name]
        ok = isinstance(values, list) and all(
            is_finite_number(v) or (name == "measured_m" and _is_nan(v)) for v in values
        )
        if not ok:
            raise ValueError(f"{where}.{name}: needs a list of finite numbers")
        series[name] = np.array(values, dtype=float)
    t, sp, meas = series["t_s"], series["setpoint_m"], series["measured_m"]
    if not (len(t) == len(sp) == len(meas)) or len(t) < MIN_SAMPLES:
        raise ValueError(f"{where}: t_s, setpoint_m, measured_m of one length ≥ {MIN_SAMPLES}")
    if t[0] < 0.0 or np.any(np.diff(t) <= 0.0) or t[-1] > test.duration_s + 1.0:
        raise ValueError(
            f"{where}.t_s: must increase from ≥ 0 to ≤ the test's {test.duration_s:g} s + 1"
        )
    if np.count_nonzero(np.isfinite(meas)) < MIN_SAMPLES:
        raise ValueError(f"{where}.measured_m: fewer than {MIN_SAMPLES} measured samples")
    return AxisRecord(test, t, sp, meas)


def _test(doc, where: str) -> AxisTest:
    names = {f.name for f in fields(AxisTest)}
    if not isinstance(doc, dict) or set(doc) != names:
        raise ValueError(f"{where}: needs exactly the fields {', '.join(sorted(names))}")
    if doc["axis"] not in AXES:
        raise ValueError(f"{where}.axis = {str(doc['axis'])[:20]!r}: allowed {', '.join(AXES)}")
    for name in names - {"axis"}:
        if not is_finite_number(doc[name]):
            raise ValueError(f"{where}.{name} = {str(doc[name])[:20]!r}: needs a finite number")
    if not isinstance(doc["step_pairs"], int):
        raise ValueError(f"{where}.step_pairs = {doc['step_pairs']!r}: needs a whole number")
    test = AxisTest(**doc)
    try:
        test.check(WIDEST_LIMITS)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc
    return test


def _is_nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)
