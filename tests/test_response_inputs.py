"""What `groundstation response` reads, generated: its flags (every one refused out of its
range naming the flag, before anything starts) and a record JSON for `--analyse`."""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import asdict, fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.response import cli
from groundstation.response.flight import AxisRecord
from groundstation.response.record import load_records, save_records
from groundstation.response.signals import AXES, AxisTest

# each ranged flag: (low, high); both ends allowed
RANGES = {
    "--hover-height": (0.7, 20.0),
    "--step": (-5.0, 5.0),
    "--step-down": (-5.0, 5.0),
    "--step-hold": (1.0, 30.0),
    "--chirp-amplitude": (0.02, 0.5),
    "--chirp-acceleration": (0.1, 10.0),
    "--chirp-start": (0.02, 3.0),
    "--chirp-end": (0.02, 3.0),
    "--chirp-duration": (1.0, 120.0),
    "--max-step": (0.05, 5.0),
    "--max-speed": (0.1, 10.0),
    "--max-acceleration": (0.1, 10.0),
    "--rate": (10.0, 100.0),
}
INTEGERS = {"--step-pairs": (1, 10), "--vehicle": (1, 16)}


@pytest.fixture
def nothing_flies(monkeypatch):
    """Fail the test if the command got as far as starting vehicles."""

    async def refuse(*_args):
        raise AssertionError("bad input reached the flight")

    monkeypatch.setattr(cli, "_fly", refuse)


def _outside(lo: float, hi: float):
    return st.one_of(
        st.floats(max_value=lo, exclude_max=True, allow_nan=False, allow_infinity=False),
        st.floats(min_value=hi, exclude_min=True, allow_nan=False, allow_infinity=False),
        st.sampled_from(["nan", "inf", "-inf", "", "x", "1e999"]),
    )


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    case=st.sampled_from(sorted(RANGES)).flatmap(
        lambda f: _outside(*RANGES[f]).map(lambda v: (f, v))
    )
)
def test_a_number_out_of_its_range_is_refused_naming_the_flag(case, nothing_flies, capsys):
    flag, value = case
    text = value if isinstance(value, str) else repr(value)
    with pytest.raises(SystemExit) as exit_:
        main(["response", "--mock", f"{flag}={text}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    lo, hi = RANGES[flag]
    assert f"argument {flag}: " in err and f"allowed a finite number in [{lo:g}, {hi:g}]" in err


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    case=st.sampled_from(sorted(INTEGERS)).flatmap(
        lambda f: st.one_of(
            st.integers(max_value=INTEGERS[f][0] - 1),
            st.integers(min_value=INTEGERS[f][1] + 1),
            st.sampled_from(["1.5", "two", ""]),
        ).map(lambda v: (f, str(v)))
    )
)
def test_a_count_out_of_its_range_is_refused_naming_the_flag(case, nothing_flies, capsys):
    flag, text = case
    with pytest.raises(SystemExit) as exit_:
        main(["response", "--mock", f"{flag}={text}"])
    assert exit_.value.code == 2
    lo, hi = INTEGERS[flag]
    assert (
        f"argument {flag}: {text!r}: allowed an integer in [{lo}, {hi}]" in capsys.readouterr().err
    )


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args(["--mock", *argv])


_in_range = st.fixed_dictionaries(
    {flag: st.floats(lo, hi) for flag, (lo, hi) in RANGES.items() if flag != "--rate"}
    | {"--step-pairs": st.integers(1, 10)}
)


@settings(max_examples=150, deadline=None)
@given(_in_range, st.lists(st.sampled_from(AXES), min_size=1, max_size=3, unique=True))
def test_flags_in_their_ranges_give_checked_tests_or_an_error_naming_a_flag(values, axes):
    argv = [f"{flag}={value!r}" for flag, value in values.items()] + ["--axes", ",".join(axes)]
    args = _parse(argv)
    try:
        tests = cli.axis_tests(args)
    except ValueError as exc:
        assert str(exc).startswith("--"), exc
        assert "allowed" in str(exc), exc
        return
    assert [t.axis for t in tests] == axes
    for t in tests:
        assert abs(t.step_m) <= args.max_step
        assert args.chirp_start <= args.chirp_end
        lowest = max(t.step_m, t.chirp_amplitude_m) if t.axis == "down" else 0.0
        assert args.hover_height - lowest >= cli.MIN_HEIGHT_M


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--step", "3"], r"--step \(≤ --max-step\): north step = 3 m: allowed \[0.05, 1.5\]"),
        (["--hover-height", "0.9", "--step-down", "0.5"], "--hover-height: .* to 0.40 m"),
        (["--chirp-amplitude", "0.5", "--max-speed", "0.2"], "--max-speed: north chirp: peak"),
        (["--chirp-start", "2.5", "--chirp-end", "1"], "--chirp-start: north chirp start = 2.5"),
        (["--axes", "north,up"], "--axes 'north,up'"),
        (["--axes", "east,east"], "--axes 'east,east'"),
        (["--vehicle", "7"], r"--vehicle 7: allowed 1\.\.4"),
        (["--write", "/nonexistent/fleet.toml"], "--write '/nonexistent/fleet.toml'"),
    ],
)
def test_bad_combinations_are_refused_before_anything_starts(flags, message, nothing_flies, capsys):
    assert main(["response", "--mock", *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("groundstation response: ") and re.search(message, err), err


# ---------------------------------------------------------------------- record JSON

_tests = st.builds(
    lambda axis, step, hold, pairs: AxisTest(axis, step, hold, pairs, chirp_s=8.0),
    st.sampled_from(AXES),
    st.sampled_from([-0.5, 0.3, 1.0]),
    st.floats(1.0, 5.0),
    st.integers(1, 3),
)


def _record(test: AxisTest, n: int = 60) -> AxisRecord:
    t = np.linspace(0.0, test.duration_s, n)
    sp = np.array([test.setpoint(v)[0] for v in t])
    return AxisRecord(test, t, sp, 0.9 * sp)


@settings(max_examples=40, deadline=None)
@given(st.lists(_tests, min_size=1, max_size=3, unique_by=lambda t: t.axis), st.text(max_size=20))
def test_a_saved_record_reads_back_as_saved(tmp_path_factory, tests, where):
    where = "".join(c for c in where if c.isprintable())
    path = tmp_path_factory.mktemp("rec") / "record.json"
    records = [_record(t) for t in tests]
    save_records(path, where, records)
    got_where, got = load_records(path)
    assert got_where == where
    for a, b in zip(records, got, strict=True):
        assert a.test == b.test
        assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.measured_m, b.measured_m)


def _doc() -> dict:
    test = AxisTest("north", chirp_s=8.0)
    r = _record(test)
    return {
        "measured_on": "the mock",
        "records": [
            {
                "test": asdict(test),
                "t_s": r.t_s.tolist(),
                "setpoint_m": r.setpoint_m.tolist(),
                "measured_m": r.measured_m.tolist(),
            }
        ],
    }


_FIELDS = [f.name for f in fields(AxisTest)]
_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=4).filter(lambda t: t not in AXES),
    st.just(math.nan),
    st.just(math.inf),
    st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
)


def _mutations():
    def series(name):
        return st.one_of(
            _JUNK.map(lambda v: (name, v)),
            st.integers(0, 59).map(lambda k: (name, ("nan", k))),
            st.integers(1, 59).map(lambda k: (name, ("drop", k))),
        )

    return st.one_of(
        st.sampled_from(_FIELDS).flatmap(lambda f: _JUNK.map(lambda v: ("test", f, v))),
        st.sampled_from(_FIELDS).map(lambda f: ("test", f, "missing")),
        st.sampled_from(["t_s", "setpoint_m", "measured_m"]).flatmap(series),
        st.sampled_from(["reverse", "duplicate axis", "empty", "too long", "not a list"]),
    )


def _apply(doc: dict, change) -> None:
    row = doc["records"][0]
    if change == "reverse":
        row["t_s"] = row["t_s"][::-1]
    elif change == "duplicate axis":
        doc["records"].append(json.loads(json.dumps(row)))
    elif change == "empty":
        doc["records"] = []
    elif change == "too long":
        doc["records"] = [row] * 4
    elif change == "not a list":
        doc["records"] = row
    elif change[0] == "test":
        _, name, value = change
        if value == "missing":
            del row["test"][name]
        else:
            row["test"][name] = value
    else:
        name, value = change
        if isinstance(value, tuple) and value[0] == "nan":
            row[name][value[1]] = math.nan
        elif isinstance(value, tuple):
            del row[name][value[1]]
        else:
            row[name] = value


@settings(max_examples=200, deadline=None)
@given(_mutations())
def test_a_damaged_record_is_refused_naming_the_file(tmp_path_factory, change):
    doc = _doc()
    _apply(doc, change)
    if change[:1] == ("measured_m",) and isinstance(change[1], tuple) and change[1][0] == "nan":
        return _still_reads(tmp_path_factory, doc)  # a gap in the measurement is allowed
    path = tmp_path_factory.mktemp("bad") / "record.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError) as err:
        load_records(path)
    assert str(err.value).startswith(f"{path}: "), err.value


def _still_reads(tmp_path_factory, doc) -> None:
    path = tmp_path_factory.mktemp("gap") / "record.json"
    path.write_text(json.dumps(doc))
    (record,) = load_records(path)[1]
    assert np.count_nonzero(np.isnan(record.measured_m)) == 1


@settings(max_examples=40, deadline=None)
@given(st.binary(max_size=200))
def test_bytes_that_are_no_record_are_refused_naming_the_file(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("bytes") / "record.json"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=f"^{path}: "):
        load_records(path)
