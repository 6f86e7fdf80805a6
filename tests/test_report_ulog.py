"""The energy report from the vehicles' own PX4 logs (ULogs): the reader's contract on
generated files, the alignment of boot time to the MCAP's UTC, the report from ULogs against
the report from the MCAP, and the command's refusals (exit 2, naming the file and field,
nothing written)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.flightlog.reader import read_flight
from groundstation.flightlog.synthetic import (
    SyntheticFlight,
    battery_sample,
    write_synthetic_flight,
)
from groundstation.flightlog.ulog import UlogError, read_ulog_battery
from groundstation.report.ulog_align import align

from .test_input_contract import EXAMPLES, PROPERTY, exits_2_cleanly, expect_contract, scratch
from .ulog_writer import ulog_bytes, write_ulog

DURATION_S = 30.0
START_UTC_NS = 1_780_000_000_000_000_000


def power_w(slot: int, t_s: float) -> float:
    """A flight's power: near idle, a take-off step at 2 s, then a ripple that repeats
    nowhere (the alignment's cross-correlation must find one peak)."""
    lift = 1.0 / (1.0 + math.exp(-8.0 * (t_s - 2.5)))
    return (
        60.0
        + 130.0 * lift
        + 3.0 * slot
        + 5.0 * math.sin(0.9 * t_s + slot)
        + 3.0 * math.sin(2.7 * t_s + 0.5 * slot)
        + 2.0 * math.sin(5.3 * t_s)
    )


def flight_ulog(
    slot: int, boot_at_start_s: float, clock_rate: float, rate_hz: float, span_s=(-4.0, 31.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What vehicle `slot`'s PX4 logs of the synthetic flight: battery samples at `rate_hz`
    of flight time over `span_s`, stamped by a boot clock that read `boot_at_start_s` at the
    flight's start and runs `clock_rate` times as fast as UTC."""
    t = np.arange(span_s[0], span_s[1], 1.0 / rate_hz) + 0.004 * slot
    v, i = zip(*(battery_sample(slot, float(tk), power_w) for tk in t), strict=True)
    boot_us = np.round((boot_at_start_s + t * clock_rate) * 1e6).astype(np.int64)
    return boot_us, np.array(v), np.array(i)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> SyntheticFlight:
    path = tmp_path_factory.mktemp("flight") / "flight.mcap"
    return write_synthetic_flight(
        path, DURATION_S, power_w=power_w, start_utc_ns=START_UTC_NS, scene=False
    )


@pytest.fixture(scope="module")
def flight(synthetic) -> Path:
    return synthetic.path


@pytest.fixture(scope="module")
def flight_log(flight):
    """The synthetic flight's log, read once for every example of the properties below."""
    return read_flight(flight)


@pytest.fixture(scope="module")
def gapped_flight(tmp_path_factory) -> Path:
    """The same flight, the radio having dropped vehicle 3's battery telemetry from 10 to
    22 s (most of FOLLOW_TRAJ, 9–24 s)."""
    path = tmp_path_factory.mktemp("gapped") / "gapped.mcap"
    write_synthetic_flight(
        path,
        DURATION_S,
        power_w=power_w,
        start_utc_ns=START_UTC_NS,
        scene=False,
        battery_gaps={2: (10.0, 22.0)},
    )
    return path


def ulog_dir(directory: Path, clock_rate: float = 1.0, rate_hz: float = 20.0) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for slot in range(4):
        battery = flight_ulog(slot, 40.0 + 3.1 * slot, clock_rate, rate_hz)
        write_ulog(directory / f"vehicle{slot + 1}.ulg", battery, sysid=slot + 1)
    return directory


def report_json(capsys, argv: list[str]) -> dict:
    assert main(["report", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


# ---------------------------------------------------------------- the reader


@PROPERTY
@given(
    n=st.integers(1, 60),
    t0=st.integers(0, 2**40),
    steps=st.lists(st.integers(1, 10**6), min_size=60, max_size=60),
    volts=st.lists(st.floats(0.5, 60.0, width=32), min_size=60, max_size=60),
    amps=st.lists(st.floats(-5.0, 200.0, width=32), min_size=60, max_size=60),
    sysid=st.one_of(st.none(), st.integers(1, 255)),
    multi_id=st.integers(0, 3),
)
def test_a_written_ulog_reads_back_sample_for_sample(n, t0, steps, volts, amps, sysid, multi_id):
    t = t0 + np.cumsum(steps[:n])
    arming = [(int(t[0]), 1), (int(t[-1]) + 1, 2)]
    raw = ulog_bytes((t, volts[:n], amps[:n]), sysid, arming, battery_multi_id=multi_id)
    tmp, path = scratch("v.ulg", raw)
    with tmp:
        b = read_ulog_battery(path)
    assert b.system_id == sysid and b.instance == multi_id
    np.testing.assert_array_equal(b.boot_us, t)
    np.testing.assert_array_equal(b.voltage_v, np.float32(volts[:n]))
    np.testing.assert_array_equal(b.current_a, np.float32(amps[:n]))
    assert b.armed_boot_us == (int(t[-1]) + 1,) and b.disarmed_boot_us == ()


@pytest.fixture(scope="module")
def valid_ulog() -> bytes:
    return ulog_bytes(
        flight_ulog(0, 40.0, 1.0, 20.0, (0.0, 6.0)),
        sysid=1,
        arming=[(41_000_000, 2), (45_000_000, 1)],
    )


@PROPERTY
@given(data=st.data())
def test_ulog_files(valid_ulog, data):
    """Flipped, cut and spliced ULogs: samples that make sense, or UlogError naming the file."""
    raw = bytearray(valid_ulog)
    for _ in range(data.draw(st.integers(1, 4))):
        how = data.draw(st.sampled_from(["flip", "truncate", "splice"]))
        at = data.draw(st.integers(0, len(raw) - 1))
        if how == "flip":
            raw[at] ^= data.draw(st.integers(1, 255))
        elif how == "truncate":
            del raw[at:]
        else:
            raw[at:at] = data.draw(st.binary(min_size=1, max_size=64))
        if len(raw) < 4:
            break
    tmp, path = scratch("v.ulg", bytes(raw))
    with tmp:
        b = expect_contract(read_ulog_battery, UlogError, path)
    if b is not None:
        assert b.boot_us.size > 0 and np.all(np.diff(b.boot_us) > 0)
        assert np.all(np.isfinite(b.voltage_v)) and np.all(b.voltage_v > 0)
        assert np.all(np.isfinite(b.current_a))


@PROPERTY
@given(data=st.binary(max_size=600), magic=st.booleans())
def test_ulog_files_from_raw_bytes(data, magic):
    tmp, path = scratch("r.ulg", (b"ULog\x01\x12\x35\x01" if magic else b"") + data)
    with tmp:
        expect_contract(read_ulog_battery, UlogError, path)


def test_a_ulog_cut_short_reads_up_to_its_last_whole_message(valid_ulog, tmp_path):
    whole = read_ulog_battery(_write(tmp_path / "whole.ulg", valid_ulog))
    cut = read_ulog_battery(_write(tmp_path / "cut.ulg", valid_ulog[: len(valid_ulog) * 2 // 3]))
    assert 0 < cut.boot_us.size < whole.boot_us.size
    np.testing.assert_array_equal(cut.current_a, whole.current_a[: cut.boot_us.size])


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    ("content", "says"),
    [
        (None, "cannot read"),
        (b"", "not a ULog file"),
        (b"\x89MCAP0\r\n" + bytes(64), "not a ULog file"),
        (b"ULog\x01\x12\x35\x01", "not a readable ULog"),
        (ulog_bytes(None), "no battery_status samples"),
        (ulog_bytes(([1, 2, 3], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])), "battery_status.voltage_v"),
    ],
)
def test_unusable_ulogs_are_refused_naming_the_file_and_field(content, says, tmp_path):
    path = tmp_path / "bad.ulg"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(UlogError) as err:
        read_ulog_battery(path)
    assert str(err.value).startswith(str(path)) and says in str(err.value), err.value


# ---------------------------------------------------------------- alignment and the report


@pytest.mark.wall_s(16)
@settings(PROPERTY, max_examples=min(EXAMPLES, 25))
@given(
    boot_s=st.floats(5.0, 5000.0),
    clock_rate=st.sampled_from([1.0, 1.0 + 50e-6, 1.0 - 50e-6, 0.995, 0.98]),
    rate_hz=st.sampled_from([5.0, 10.0, 20.0, 50.0]),
)
def test_a_ulog_is_placed_on_the_flight_clock_within_5_ms(flight_log, boot_s, clock_rate, rate_hz):
    """Whatever its boot time and clock rate (a crystal's ppm, a lockstep simulator below
    real time), each ULog sample lands within 5 ms of the UTC it was taken at."""
    log = flight_log
    for slot in (0, 3):
        t, v, i = flight_ulog(slot, boot_s, clock_rate, rate_hz)
        tmp, path = scratch("v.ulg", ulog_bytes((t, v, i), sysid=slot + 1))
        with tmp:
            b = read_ulog_battery(path)
        a = align(b, log.batteries[slot], f"slot {slot}")
        truth = START_UTC_NS + (t / 1e6 - boot_s) / clock_rate * 1e9
        inside = (truth >= log.batteries[slot].utc_ns[0]) & (
            truth <= log.batteries[slot].utc_ns[-1]
        )
        err_ms = np.abs(a.to_utc_ns(t) - truth)[inside] / 1e6
        assert err_ms.max() < 5.0, (slot, err_ms.max(), a)


@settings(PROPERTY, max_examples=min(EXAMPLES, 25))
@given(
    boot_s=st.floats(5.0, 5000.0),
    clock_rate=st.sampled_from([1.0, 1.0 - 20e-6, 0.98, 0.7, 1 / 2.07]),
    jitter_ms=st.sampled_from([0.0, 2.0, 10.0]),
    seed=st.integers(0, 2**32 - 1),
)
def test_telemetry_samples_that_are_the_ulogs_own_pin_its_clock(
    synthetic, flight_log, boot_s, clock_rate, jitter_ms, seed
):
    """A ULog that logged every sample the telemetry carried (and more between them), on
    a clock down to half of UTC's rate (a lockstep simulator at real-time factor 0.48, as
    one PX4 flight here) and with the radio's latency jittering: each telemetry sample is
    paired with its own, and the ULog lands within 3 ms + the jitter of the truth."""
    log = flight_log
    rng = np.random.default_rng(seed)
    slot = 1
    utc = synthetic.battery_utc_ns[slot]
    flight_s = (utc - START_UTC_NS) / 1e9
    extra = np.sort(rng.uniform(flight_s[0], flight_s[-1], flight_s.size))  # samples the
    t_s = np.concatenate([flight_s, extra])  # radio never carried
    v = np.concatenate(
        [synthetic.voltage_v[slot], [battery_sample(slot, x, power_w)[0] for x in extra]]
    )
    i = np.concatenate(
        [synthetic.current_a[slot], [battery_sample(slot, x, power_w)[1] for x in extra]]
    )
    order = np.argsort(t_s)
    t_s, v, i = t_s[order], v[order], i[order]
    # PX4 stamps a sample before the radio carries it: the latency jitters
    stamped = t_s - np.abs(rng.normal(0.0, jitter_ms / 1e3, t_s.size)) if jitter_ms else t_s
    boot_us = np.round((boot_s + stamped * clock_rate) * 1e6).astype(np.int64)
    keep = np.concatenate([[True], np.diff(boot_us) > 0])
    tmp, path = scratch("v.ulg", ulog_bytes((boot_us[keep], v[keep], i[keep]), sysid=2))
    with tmp:
        b = read_ulog_battery(path)
    a = align(b, log.batteries[slot], "vehicle2")
    assert a.method == "same samples" and a.anchors_boot_us.size > 0.3 * utc.size, a
    truth = START_UTC_NS + t_s[keep] * 1e9
    err_ms = np.abs(a.to_utc_ns(boot_us[keep]) - truth) / 1e6
    assert np.median(err_ms) < 1.0 + jitter_ms and err_ms.max() < 3.0 + 4 * jitter_ms, a
    assert a.utc_per_boot_s == pytest.approx(1 / clock_rate, rel=1e-3)


def test_the_report_from_ulogs_agrees_with_the_mcap_within_2_percent(flight, tmp_path, capsys):
    """`report LOG --ulog-dir DIR` (ULogs at 20 Hz, a clock 2 % slow): Table 5 from the ULogs
    beside the MCAP's; total power and power spread within 2 % of each other."""
    out = report_json(
        capsys,
        [
            str(flight),
            "--ulog-dir",
            str(ulog_dir(tmp_path / "sd", 0.98)),
            "--out",
            str(tmp_path / "rep"),
        ],
    )
    ulog, mcap = out["log"], out["compare"]
    assert ulog["battery_source"] == "PX4 ULogs" and mcap["battery_source"] == "MCAP telemetry"
    for key in ("avg_total_power_w", "avg_power_std_w"):
        assert ulog[key] == pytest.approx(mcap[key], rel=0.02), key
    assert ulog["duration_s"] == pytest.approx(mcap["duration_s"], abs=0.1)
    assert [u["vehicle"].split()[0] for u in out["ulogs"]] == [f"vehicle{k}" for k in (1, 2, 3, 4)]
    assert all(u["rate_hz"] == pytest.approx(20.0 / 0.98, rel=1e-3) for u in out["ulogs"])
    assert all(u["clock_drift_ms"] > 100 for u in out["ulogs"])  # 2 % of the flight
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == sorted(
        ["report.md", "report.html", "power.png", "tensions.png"]
    )
    assert "PX4 ULogs" in (tmp_path / "rep" / "report.md").read_text()


def test_where_the_radio_dropped_telemetry_the_ulog_gives_the_true_figures(
    flight, gapped_flight, tmp_path, capsys
):
    """Vehicle 3's battery telemetry lost over most of FOLLOW_TRAJ: the MCAP's report bridges
    the gap with a straight line; the report from the ULogs is the full flight's."""
    sd = str(ulog_dir(tmp_path / "sd"))
    full = report_json(capsys, [str(flight), "--out", str(tmp_path / "a")])
    out = report_json(capsys, [str(gapped_flight), "--ulog-dir", sd, "--out", str(tmp_path / "b")])
    from_ulogs, bridged = out["log"], out["compare"]
    for key in ("avg_total_power_w", "avg_power_std_w"):
        assert from_ulogs[key] == pytest.approx(full[key], rel=0.005), key
    key = "avg_power_std_w"
    assert abs(from_ulogs[key] - full[key]) < abs(bridged[key] - full[key]) / 3
    assert from_ulogs["energy_per_vehicle_wh"][2] == pytest.approx(
        full["energy_per_vehicle_wh"][2], rel=0.002
    )


def test_named_ulogs_and_the_best_of_several_per_vehicle(flight, tmp_path, capsys):
    """`--ulog NAME=PATH` for two vehicles, the other two from a folder that also holds a
    ULog of another flight for each (an SD card keeps every boot's): the flight's own are
    taken, by their battery current."""
    sd = ulog_dir(tmp_path / "sd")
    other = tmp_path / "sd" / "other"
    other.mkdir()
    for slot in range(4):
        t, v, i = flight_ulog(slot, 10.0, 1.0, 20.0)
        write_ulog(other / f"v{slot}.ulg", (t, v, i[::-1].copy()), sysid=slot + 1)
    out = report_json(
        capsys,
        [
            str(flight),
            "--ulog",
            f"vehicle2={sd / 'vehicle2.ulg'}",
            "--ulog",
            str(sd / "vehicle4.ulg"),
            "--ulog-dir",
            str(sd),
            "--out",
            str(tmp_path / "rep"),
        ],
    )
    files = [Path(u["file"]).name for u in out["ulogs"]]
    assert files == ["vehicle1.ulg", "vehicle2.ulg", "vehicle3.ulg", "vehicle4.ulg"], files


def test_the_text_table_sets_the_sources_side_by_side(flight, tmp_path, capsys):
    sd = ulog_dir(tmp_path / "sd")
    assert main(["report", str(flight), "--ulog-dir", str(sd), "--out", str(tmp_path / "r")]) == 0
    text = capsys.readouterr().out
    assert "1: synthetic, PX4 ULogs" in text and "2: synthetic, MCAP telemetry" in text
    assert "aligned by battery current" in text and "20.0 Hz" in text


# ---------------------------------------------------------------- refusals


def _refused(capsys, argv: list[str], scratch_dir: Path, *says: str) -> None:
    err = exits_2_cleanly(capsys, ["report", *argv], scratch_dir)
    for s in says:
        assert s in err, (s, err)


@pytest.mark.wall_s(7)
def test_refusals_name_the_file_the_vehicle_and_the_field(flight, tmp_path, capsys):
    sd = ulog_dir(tmp_path / "sd")
    v1 = sd / "vehicle1.ulg"
    bad = tmp_path / "sd2"
    bad.mkdir()
    no_battery = write_ulog(bad / "nobat.ulg", None, sysid=1)
    corrupt = bad / "corrupt.ulg"
    # a data message of a subscription the file never made: pyulog's sign of corrupt data
    corrupt.write_bytes(v1.read_bytes() + struct.pack("<HBH4s", 6, ord("D"), 0xFFFF, b"junk"))
    header_only = bad / "cut.ulg"
    header_only.write_bytes(v1.read_bytes()[:12])
    stranger = write_ulog(bad / "stranger.ulg", flight_ulog(0, 40.0, 1.0, 20.0), sysid=9)
    t, v, _ = flight_ulog(0, 40.0, 1.0, 20.0)
    unrelated = np.full(t.size, 15.0) + np.sin(np.arange(t.size) * 0.37)  # another flight's
    other_flight = write_ulog(bad / "other.ulg", (t, v, unrelated), sysid=1)
    t, v, _ = flight_ulog(0, 40.0, 1.0, 20.0)
    sih = write_ulog(bad / "sih.ulg", (t, v, np.full(t.size, -1.0)), sysid=1)
    log, out = str(flight), ["--out", str(tmp_path / "rep")]
    cases = [
        ([log, "--ulog", f"vehicle9={v1}", *out], "no vehicle 'vehicle9'", "vehicle1, vehicle2"),
        ([log, "--ulog", f"vehicle2={v1}", *out], "MAV_SYS_ID is 1", "system id 2"),
        ([log, "--ulog", str(v1), *out], "no ULog for vehicle2 (slot 1, sysid 2)"),
        ([log, "--ulog", str(tmp_path / "gone.ulg"), *out], "gone.ulg: cannot read"),
        ([log, "--ulog", str(no_battery), *out], "nobat.ulg: no battery_status"),
        ([log, "--ulog", str(header_only), *out], "cut.ulg: not a readable ULog"),
        ([log, "--ulog", str(stranger), *out], "MAV_SYS_ID 9 is none of the flight's"),
        ([log, "--ulog", str(other_flight), *out], "other.ulg", "does not match vehicle1"),
        (
            [log, "--ulog", str(sih), *out],
            "sih.ulg: battery_status.current_a is negative",
            "no current sensor",
        ),
        ([log, "--ulog", str(v1), "--ulog", str(v1), *out], "a second ULog for vehicle1"),
        ([log, "--ulog-dir", str(tmp_path / "none"), *out], "not a directory"),
        ([log, "--ulog-dir", str(sd), "--compare", log, *out], "--compare with --ulog"),
    ]
    for argv, *says in cases:
        _refused(capsys, argv, tmp_path, *says)
    # a damaged ULog is refused whichever way it is given
    err = exits_2_cleanly(capsys, ["report", log, "--ulog", str(corrupt), *out], tmp_path)
    assert "corrupt.ulg: damaged ULog" in err, err
    assert not (tmp_path / "rep").exists()


def test_a_vehicle_without_telemetry_cannot_be_aligned(tmp_path, capsys):
    """No battery telemetry of a vehicle at all: nothing to tie its ULog to the flight's
    clock, said naming the file and the vehicle."""
    log = tmp_path / "f.mcap"
    write_synthetic_flight(
        log,
        DURATION_S,
        power_w=power_w,
        start_utc_ns=START_UTC_NS,
        scene=False,
        battery_slots=(0, 1, 3),
    )
    sd = ulog_dir(tmp_path / "sd")
    _refused(
        capsys,
        [str(log), "--ulog-dir", str(sd), "--out", str(tmp_path / "rep")],
        tmp_path,
        "vehicle3.ulg: cannot align",
        "0 battery samples of vehicle3",
    )
    assert not (tmp_path / "rep").exists()  # nothing half-written
