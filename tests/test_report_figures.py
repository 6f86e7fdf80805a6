"""Report figures from a recorded flight equal those computed here, independently, from the
raw battery samples and commanded tensions the recorder was given."""

import json

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.flightlog import read_flight
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.report.energy import analyse


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    return {
        "a": write_synthetic_flight(d / "a.mcap", duration_s=20.0),
        "flat": write_synthetic_flight(
            d / "flat.mcap", duration_s=20.0, power_w=lambda slot, t: 180.0 + 4.0 * slot
        ),
    }


def follow_traj_span(flight) -> tuple[int, int]:
    start = next(t for t, _, to in flight.transitions if to == "FOLLOW_TRAJ")
    end = next(t for t, frm, _ in flight.transitions if frm == "FOLLOW_TRAJ")
    return start, end


def independent_figures(
    flight, start_ns: int, end_ns: int, tension_span: tuple[int, int] | None = None
) -> dict[str, float]:
    """The paper's §V.D definitions, on a fine grid of our own (10 001 points); tensions over
    `tension_span` (default the same span)."""
    t = np.linspace(start_ns, end_ns, 10_001)
    power = np.column_stack(
        [
            np.interp(t, flight.battery_utc_ns[k], flight.voltage_v[k] * flight.current_a[k])
            for k in sorted(flight.battery_utc_ns)
        ]
    )
    total = power.sum(axis=1)
    t_lo, t_hi = tension_span or (start_ns, end_ns)
    in_seg = (flight.tension_utc_ns >= t_lo) & (flight.tension_utc_ns <= t_hi)
    energy_wh = np.trapezoid(power, (t - t[0]) / 1e9, axis=0) / 3600
    return {
        "avg_tension_variance_n2": (
            np.var(flight.tensions_n[in_seg], axis=1).mean() if in_seg.any() else np.nan
        ),
        "avg_individual_power_w": power.mean(),
        "avg_total_power_w": total.mean(),
        "avg_power_std_w": power.std(axis=1).mean(),
        "energy_spread_wh": energy_wh.max() - energy_wh.min(),
        "total_energy_wh": energy_wh.sum(),
    }


def test_follow_traj_figures_equal_independent_computation(flights):
    flight = flights["a"]
    start, end = follow_traj_span(flight)
    figures = analyse(read_flight(flight.path)).figures
    assert figures.segment == "FOLLOW_TRAJ"
    assert figures.duration_s == pytest.approx((end - start) / 1e9, abs=0.02)
    for key, expected in independent_figures(flight, start, end).items():
        assert getattr(figures, key) == pytest.approx(expected, rel=2e-3), key


def test_whole_flight_figures_equal_independent_computation(flights):
    flight = flights["a"]
    # Power: every vehicle has samples on both sides only between the latest first sample and
    # the earliest last sample. Tensions: every tick of the flight.
    start = max(int(t[0]) for t in flight.battery_utc_ns.values())
    end = min(int(t[-1]) for t in flight.battery_utc_ns.values())
    figures = analyse(read_flight(flight.path), whole_flight=True).figures
    assert figures.segment == "whole flight"
    all_ticks = (int(flight.tension_utc_ns[0]), int(flight.tension_utc_ns[-1]))
    for key, expected in independent_figures(flight, start, end, all_ticks).items():
        assert getattr(figures, key) == pytest.approx(expected, rel=2e-3), key


def test_constant_power_gives_closed_form_figures(flights):
    flight = flights["flat"]
    start, end = follow_traj_span(flight)
    figures = analyse(read_flight(flight.path)).figures
    powers = np.array([180.0, 184.0, 188.0, 192.0])
    assert figures.avg_individual_power_w == pytest.approx(powers.mean(), rel=1e-9)
    assert figures.avg_total_power_w == pytest.approx(powers.sum(), rel=1e-9)
    assert figures.avg_power_std_w == pytest.approx(powers.std(), rel=1e-9)
    np.testing.assert_allclose(
        figures.energy_per_vehicle_wh, powers * figures.duration_s / 3600, rtol=1e-9
    )
    assert figures.duration_s == pytest.approx((end - start) / 1e9, abs=0.02)


def test_cli_json_and_files(flights, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["report", str(flights["a"].path), "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "avg_tension_variance_n2",
        "avg_individual_power_w",
        "avg_total_power_w",
        "avg_power_std_w",
        "energy_per_vehicle_wh",
        "energy_spread_wh",
    ):
        assert key in data
    assert data["segment"] == "FOLLOW_TRAJ" and data["complete"] is True
    for name in ("power.png", "tensions.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "power.png" in (out / "report.md").read_text()
    assert '<img src="tensions.png"' in (out / "report.html").read_text()


def test_cli_compare_side_by_side_with_differences(flights, tmp_path, capsys):
    a, b = str(flights["a"].path), str(flights["flat"].path)
    assert main(["report", a, "--compare", b, "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("avg_total_power_w", "avg_power_std_w", "avg_tension_variance_n2"):
        assert data["difference"][key] == pytest.approx(data["log"][key] - data["compare"][key])
    assert main(["report", a, "--compare", b, "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "Average total power (W)" in text and "Δ (1 − 2)" in text
    assert "a.mcap" in text and "flat.mcap" in text


def test_compare_across_fleet_sizes(flights, tmp_path, capsys):
    """A four-vehicle flight against a three-vehicle one: fleet-level figures side by side,
    per-vehicle rows and tension plots for each flight's own vehicles."""
    three = write_synthetic_flight(tmp_path / "three.mcap", 20.0, battery_rates_hz=(10, 7, 5))
    a, b, out = str(flights["a"].path), str(three.path), tmp_path / "out"
    assert main(["report", a, "--compare", b, "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["log"]["n_vehicles"], data["compare"]["n_vehicles"]) == (4, 3)
    assert len(data["compare"]["energy_per_vehicle_wh"]) == 3
    own = analyse(read_flight(three.path)).figures
    assert data["compare"]["avg_total_power_w"] == pytest.approx(own.avg_total_power_w)
    key = "avg_individual_power_w"
    assert data["difference"][key] == pytest.approx(data["log"][key] - data["compare"][key])
    for name in ("power.png", "tensions.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["report", a, "--compare", b, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Fleets differ ([1] 4 vehicles, [2] 3 vehicles)" in text
    slot3 = next(line for line in text.splitlines() if line.startswith("Energy, vehicle slot 3"))
    assert slot3.split()[-3:] == ["—", "—", "—"]
    assert "Fleets differ" in (out / "report.md").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "three.mcap"]  # no temp left


def test_whole_flight_that_never_reached_hover(tmp_path, capsys):
    """A flight that ended in TAKE_OFF (SAFETY, then down) has batteries but no commanded
    tensions: --whole-flight gives its power and energy and says there is no tension figure."""
    flight = write_synthetic_flight(
        tmp_path / "short.mcap",
        10.0,
        phases=(("TAKE_OFF", 0.0), ("SAFETY", 0.4), ("GROUND", 1.0)),
        tensions_in=("HOVER", "FOLLOW_TRAJ"),
    )
    assert flight.tensions_n.shape == (0, 4)
    assert main(["report", str(flight.path), "--out", str(tmp_path / "o")]) == 2
    assert "no FOLLOW_TRAJ segment" in capsys.readouterr().err
    argv = ["report", str(flight.path), "--whole-flight", "--out", str(tmp_path / "o")]
    assert main([*argv, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    start = max(int(t[0]) for t in flight.battery_utc_ns.values())
    end = min(int(t[-1]) for t in flight.battery_utc_ns.values())
    expected = independent_figures(flight, start, end)
    for key in (
        "avg_individual_power_w",
        "avg_total_power_w",
        "avg_power_std_w",
        "energy_spread_wh",
        "total_energy_wh",
    ):
        assert data[key] == pytest.approx(expected[key], rel=2e-3), key
    assert len(data["energy_per_vehicle_wh"]) == 4
    assert data["avg_tension_variance_n2"] is None
    assert any("never reached HOVER" in n and "SAFETY" in n for n in data["notes"])
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "no commanded cable tensions" in text
    row = next(line for line in text.splitlines() if line.startswith("Average cable tension"))
    assert row.endswith("not measured")
    assert (tmp_path / "o" / "tensions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.wall_s(7)
def test_the_tracking_rows_give_the_error_and_swing_written(tmp_path, capsys):
    """A flight whose payload stood 0.12 m off its reference in FOLLOW_TRAJ and whose sector
    angles swung by 5° at 1.5 Hz: the report's rows give that error, the sine's swing (its
    rms through the 2 s moving mean) at 1.5 Hz, and the JSON the same per cable."""
    amp_rad, freq_hz = np.radians(5.0), 1.5
    flight = write_synthetic_flight(
        tmp_path / "swing.mcap", duration_s=40.0, swing=(amp_rad, freq_hz), follow_error_m=0.12
    )
    report = analyse(read_flight(flight.path))
    t = report.tracking
    assert t.max_error_m == pytest.approx(0.12) and t.rms_error_m == pytest.approx(0.12)
    w, rate = 100, 50.0
    boxcar = np.sin(np.pi * freq_hz * w / rate) / (w * np.sin(np.pi * freq_hz / rate))
    expected_deg = 5.0 / np.sqrt(2) * abs(1 - boxcar)
    assert t.swing_deg == pytest.approx((expected_deg,) * 4, rel=0.05)
    assert t.swing_peak_hz == pytest.approx((freq_hz,) * 4, abs=0.06)
    assert main(["report", str(flight.path), "--json", "--out", str(tmp_path / "r")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["tracking"]["max_error_m"] == pytest.approx(0.12)
    assert data["tracking"]["swing_deg"] == pytest.approx([expected_deg] * 4, rel=0.05)


def test_the_phase_table_gives_each_phase_its_own_error_and_swing(tmp_path, capsys):
    """A flight whose sector angles swung 1° at 0.8 Hz in HOVER, 6° at 1.5 Hz in FOLLOW_TRAJ
    and 4° at 2 Hz in LANDING, the payload 0.12 m off its
    reference in FOLLOW_TRAJ only: the per-phase rows give each phase its own, in the order
    the flight entered them, in the text, Markdown and JSON."""
    swings = {"HOVER": (np.radians(1.0), 0.8), "FOLLOW_TRAJ": (np.radians(6.0), 1.5)}
    swings["LANDING"] = (np.radians(4.0), 2.0)
    flight = write_synthetic_flight(
        tmp_path / "phases.mcap", duration_s=60.0, swings=swings, follow_error_m=0.12
    )
    report = analyse(read_flight(flight.path))
    by_state = {f.state: f for f in report.phases}
    assert [f.state for f in report.phases] == ["TAKE_OFF", "HOVER", "FOLLOW_TRAJ", "LANDING"]
    assert by_state["HOVER"].stays == 2 and by_state["FOLLOW_TRAJ"].stays == 1
    assert by_state["HOVER"].duration_s == pytest.approx(0.25 * 60.0, abs=0.05)
    assert by_state["FOLLOW_TRAJ"].max_error_m == pytest.approx(0.12)
    assert by_state["HOVER"].max_error_m == pytest.approx(0.0, abs=1e-9)
    w, rate = 100, 50.0
    for state, (amp_rad, freq_hz) in swings.items():
        f = by_state[state]
        boxcar = np.sin(np.pi * freq_hz * w / rate) / (w * np.sin(np.pi * freq_hz / rate))
        expected_deg = np.degrees(amp_rad) / np.sqrt(2) * abs(1 - boxcar)
        assert f.swing_deg == pytest.approx(expected_deg, rel=0.1), state
        assert f.swing_peak_hz == pytest.approx(freq_hz, abs=0.1), state
        assert f.worst_cable is not None
    # TAKE_OFF's angles are still: no swing, and no reference to err against
    take_off = by_state["TAKE_OFF"]
    assert take_off.swing_deg == pytest.approx(0.0, abs=1e-9)

    assert main(["report", str(flight.path), "--out", str(tmp_path / "r")]) == 0
    text = capsys.readouterr().out
    table = text[text.index("Per phase: payload error and sector-angle swing") :].splitlines()
    follow = next(line for line in table if " FOLLOW_TRAJ " in line)
    assert "0.120" in follow and f"{by_state['FOLLOW_TRAJ'].swing_deg:.2f}" in follow
    md = (tmp_path / "r" / "report.md").read_text()
    assert "## Per phase: payload error and sector-angle swing" in md
    assert "| 1 | LANDING |" in md
    assert "<h2>Per phase: payload error" in (tmp_path / "r" / "report.html").read_text()
    assert main(["report", str(flight.path), "--json", "--out", str(tmp_path / "r")]) == 0
    phases = json.loads(capsys.readouterr().out)["phases"]
    assert [p["state"] for p in phases] == ["TAKE_OFF", "HOVER", "FOLLOW_TRAJ", "LANDING"]
    assert phases[2]["swing_deg"] == pytest.approx(by_state["FOLLOW_TRAJ"].swing_deg)
