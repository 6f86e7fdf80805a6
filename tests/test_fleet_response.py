"""The fleet file's [airframe.response]: read, validated with errors naming the file, the
field and its range, and written back without touching the rest of the file."""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.fleet.config import (
    RESPONSE_AXES,
    RESPONSE_FIELDS,
    AxisResponse,
    FleetConfigError,
    VehicleResponse,
    dump_fleet,
    load_fleet,
    parse_fleet,
    response_toml,
    write_response,
)

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
SOURCE = "fleet.toml"


def _axis(**over) -> dict:
    values = {
        "natural_frequency_radps": 4.0,
        "damping_ratio": 0.7,
        "delay_s": 0.05,
        "fit_percent": 80.0,
        "rise_time_s": 1.5,
        "overshoot_percent": 8.0,
    }
    return {**values, **over}


def _doc(response) -> dict:
    doc = tomllib.loads(FLEET.read_text())
    doc["airframe"]["response"] = response
    return doc


def _parse(response):
    return parse_fleet(_doc(response), SOURCE, FLEET.parent)


def _good() -> dict:
    return {"measured_on": "the mock", **{a: _axis() for a in RESPONSE_AXES}}


def test_a_fleet_without_response_has_none_and_one_with_it_reads_it():
    assert load_fleet(FLEET).vehicle_response is None
    response = _parse(_good()).vehicle_response
    assert response.north == AxisResponse(4.0, 0.7, 0.05, 80.0, 1.5, 8.0)
    assert response.measured_on == "the mock"


def _within(name: str):
    """Every finite value of field `name`'s range (a fit % has no lower bound)."""
    lo, hi, _ = RESPONSE_FIELDS[name]
    low = None if lo == -math.inf else lo
    return st.floats(low, hi, allow_nan=False, allow_infinity=False)


_in_range = st.sampled_from(RESPONSE_AXES).flatmap(
    lambda axis: st.sampled_from(list(RESPONSE_FIELDS)).flatmap(
        lambda name: _within(name).map(lambda v: (axis, name, v))
    )
)


@settings(max_examples=60, deadline=None)
@given(_in_range)
def test_every_value_in_range_is_read_as_written(case):
    axis, name, value = case
    doc = _good()
    doc[axis][name] = value
    assert getattr(getattr(_parse(doc).vehicle_response, axis), name) == value


def _out_of_range(name: str):
    lo, hi, _ = RESPONSE_FIELDS[name]
    below = (
        st.just(-math.inf)
        if lo == -math.inf
        else st.floats(max_value=lo, exclude_max=True, allow_nan=False)
    )
    return st.one_of(
        below,
        st.floats(min_value=hi, exclude_min=True, allow_nan=False),
        st.just(math.nan),
        st.text(max_size=5),
        st.booleans(),
        st.lists(st.integers(), max_size=2),
    )


_bad_value = st.sampled_from(RESPONSE_AXES).flatmap(
    lambda axis: st.sampled_from(list(RESPONSE_FIELDS)).flatmap(
        lambda name: _out_of_range(name).map(lambda v: (axis, name, v))
    )
)


@settings(max_examples=60, deadline=None)
@given(_bad_value)
def test_a_value_out_of_range_is_refused_naming_file_field_and_range(case):
    axis, name, value = case
    doc = _good()
    doc[axis][name] = value
    lo, hi, unit = RESPONSE_FIELDS[name]
    with pytest.raises(FleetConfigError) as err:
        _parse(doc)
    text = str(err.value)
    assert text.startswith(f"{SOURCE}: airframe.response.{axis}.{name} = ")
    allowed = f"(-∞, {hi:g}]" if lo == -math.inf else f"[{lo:g}, {hi:g}]"
    assert text.endswith(f"allowed {allowed} {unit}".rstrip()), text


def test_a_fit_has_no_lower_bound_but_no_more_than_100_percent():
    doc = _good()
    doc["north"]["fit_percent"] = -1234.5  # a chirp the model explains worse than its mean
    assert _parse(doc).vehicle_response.north.fit_percent == -1234.5
    doc["north"]["fit_percent"] = 100.5
    with pytest.raises(
        FleetConfigError,
        match=r"^fleet.toml: airframe.response.north.fit_percent = '100.5': allowed \(-∞, 100\] %$",
    ):
        _parse(doc)


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=8), st.floats(0, 1), max_size=3))
def test_unknown_or_missing_fields_are_refused_by_name(extra):
    doc = _good()
    doc["north"] = {**doc["north"], **extra}
    unknown = set(extra) - set(RESPONSE_FIELDS)
    if not unknown:
        assert _parse(doc).vehicle_response is not None
        return
    with pytest.raises(FleetConfigError, match=r"airframe.response.north: unknown field"):
        _parse(doc)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("east"), "airframe.response: missing table east"),
        (lambda d: d["down"].pop("delay_s"), "airframe.response.down: missing field delay_s"),
        (lambda d: d.update(up={}), r"airframe.response: unknown field\(s\) \['up'\]"),
        (lambda d: d.update(measured_on=3), "airframe.response.measured_on = '3': allowed text"),
        (lambda d: d.update(north=1.0), "airframe.response.north: must be a table"),
    ],
)
def test_structure_errors_name_the_table(edit, message):
    doc = _good()
    edit(doc)
    with pytest.raises(FleetConfigError, match=message):
        _parse(doc)


def _copy_fleet(tmp_path: Path) -> Path:
    """missions/fleet.toml and the parameter files it names, copied under `tmp_path`."""
    fleet = tmp_path / "missions" / "fleet.toml"
    fleet.parent.mkdir()
    shutil.copy(FLEET, fleet)
    shutil.copytree(ROOT / "firmware_params", tmp_path / "firmware_params")
    return fleet


def test_write_response_replaces_only_that_table_and_round_trips(tmp_path):
    fleet = _copy_fleet(tmp_path)
    before = fleet.read_text()
    first = VehicleResponse(*(AxisResponse(4.0, 0.7, 0.05, 80.0, 1.5, 8.0),) * 3, "mock")
    assert write_response(fleet, first).vehicle_response == first
    second = VehicleResponse(*(AxisResponse(3.0, 0.9, 0.1, 60.0, 2.0, 12.5),) * 3, "PX4 SIH")
    written = write_response(fleet, second)
    assert written.vehicle_response == second
    text = fleet.read_text()
    assert text.count("[airframe.response]") == 1
    assert text.startswith(before.rstrip("\n"))
    again = fleet.with_name("again.toml")
    again.write_text(dump_fleet(written, fleet.parent))
    assert load_fleet(again).vehicle_response == second


def test_write_response_keeps_the_comments_over_the_table_after_the_old_one(tmp_path):
    fleet = _copy_fleet(tmp_path)
    old = VehicleResponse(*(AxisResponse(4.0, 0.7, 0.05, 80.0, 1.5, 8.0),) * 3, "mock")
    text = fleet.read_text()
    tables = "\n".join(
        [
            "[airframe.response]",
            "# the old measurement's own note",
            'measured_on = "mock"',
            "",
            "# over the old north table",
            *response_toml(old)[2:],
            "",
            "# Safety limits: over [limits],",
            "",
            "# and its second paragraph",
            "[limits]",
        ]
    )
    fleet.write_text(text.replace("[limits]", tables, 1))
    new = VehicleResponse(*(AxisResponse(3.0, 0.9, 0.1, 60.0, 2.0, 12.5),) * 3, "PX4 SIH")
    assert write_response(fleet, new).vehicle_response == new
    written = fleet.read_text()
    before_limits = text[: text.index("[limits]")]
    kept = "# Safety limits: over [limits],\n\n# and its second paragraph\n[limits]"
    assert written.startswith(before_limits + kept), written
    for gone in ("the old measurement's own note", "over the old north table"):
        assert gone not in written
    assert written.count("[airframe.response]") == 1
    assert write_response(fleet, new) and fleet.read_text() == written  # stable


def test_write_response_writes_a_very_poor_fit(tmp_path):
    fleet = _copy_fleet(tmp_path)
    poor = AxisResponse(0.3, 3.0, 0.5, -412.3456, 2.0, 0.0)  # a chirp that did not fit at all
    response = VehicleResponse(poor, poor, poor, "PX4 SIH")
    written = write_response(fleet, response)
    assert written.vehicle_response.north.fit_percent == -412.3456
    assert load_fleet(fleet).vehicle_response == response


def test_write_response_refuses_values_out_of_range_and_leaves_the_file(tmp_path):
    fleet = _copy_fleet(tmp_path)
    before = fleet.read_text()
    bad = VehicleResponse(*(AxisResponse(100.0, 0.7, 0.05, 80.0, 1.5, 8.0),) * 3)
    with pytest.raises(
        FleetConfigError,
        match=r"north.natural_frequency_radps = '100.0': allowed \[0.3, 60\] rad/s",
    ):
        write_response(fleet, bad)
    assert fleet.read_text() == before
