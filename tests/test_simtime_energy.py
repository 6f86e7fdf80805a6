"""The paper's Table 5 comparison in simulated time: the hardware mission's default script
flown once with each controller (the proposed `ldp` and the `baseline`), each logged as the
flight software logs it, then the report's energy figures from the two logs, checked
against an independent computation from the raw messages (read with the mcap package's own
reader) and compared as the paper compares them.

The flights and comparison the real-time mock flights asserted (`tests/test_fly_mock.py`
before issue 22), with every tick on time.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.report.cli import report_for
from tests.simtime_support import (
    PERIOD_S,
    TRACKING_BOUNDS_M,
    assert_all_down_and_disarmed,
    fly_recorded,
    ticks,
    transitions,
)

# CPU-bound for seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

ENERGY_KEYS = (
    "avg_tension_variance_n2",
    "avg_individual_power_w",
    "avg_total_power_w",
    "avg_power_std_w",
)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """Each controller's flight and its log."""
    return {
        controller: fly_recorded(
            tmp_path_factory.mktemp(controller), runner_config=RunnerConfig(controller=controller)
        )
        for controller in ("ldp", "baseline")
    }


@pytest.mark.parametrize("controller", ["ldp", "baseline"])
def test_either_controller_flies_the_whole_mission_within_bounds(flights, controller):
    flight, _ = flights[controller]
    result = flight.result
    assert result.ok, result
    assert transitions(flight.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]
    assert result.preflight.ok and len(result.preflight.checks) == 9
    assert result.preflight.checks[1].name == "log space"  # the recorder is watched
    follow = ticks(flight.records, State.FOLLOW_TRAJ)
    assert follow[-1].plan_time_s >= 10.5 - PERIOD_S  # the whole 10.5 s plan ...
    assert len(follow) >= 10.5 * 50 - 1  # ... at 50 Hz, every tick
    errors = np.array([t.command.position_error_m for t in follow])
    max_bound, rms_bound = TRACKING_BOUNDS_M[controller]
    assert errors.max() <= max_bound, errors.max()
    assert np.sqrt(np.mean(errors**2)) <= rms_bound
    assert result.max_tracking_error_m == pytest.approx(errors.max())
    # the payload got to B and back: A + [1.5, 1.8, -0.9] within 0.45 m at some point
    origin = follow[0].command.x_ref[0:3]
    pos = np.array([t.snapshot.payload.pos_ned_m for t in follow])
    b_ned = origin + np.array([1.5, 1.8, -0.9])
    assert np.min(np.linalg.norm(pos - b_ned, axis=1)) < 0.45
    assert np.linalg.norm(pos[-1] - origin) < 0.45
    assert_all_down_and_disarmed(flight.truth)
    assert flight.truth["payload"]["pos_ned_m"][2] > -0.2  # resting on the ground


def _independent_figures(path) -> dict[str, float]:
    """§V.D of the paper from the raw messages: power V·I per battery sample, each vehicle
    interpolated onto one 1 ms grid over FOLLOW_TRAJ, total and std across vehicles per
    instant, averaged; tension variance across cables per commanded tick, averaged."""
    battery: dict[int, list[tuple[int, float]]] = {}
    tensions, moves = [], []
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            if channel.message_encoding != "json":  # the 3D scene's protobuf channels
                continue
            msg = json.loads(message.data)
            if channel.topic.endswith("/battery"):
                battery.setdefault(msg["slot"], []).append(
                    (message.log_time, msg["voltage_v"] * msg["current_a"])
                )
            elif channel.topic == "/control/cable_command":
                tensions.append((message.log_time, msg["tensions_n"]))
            elif channel.topic == "/mission/transition":
                moves.append((message.log_time, msg["from_state"], msg["to_state"]))
    start = next(t for t, _, to in moves if to == "FOLLOW_TRAJ")
    end = next(t for t, frm, _ in moves if frm == "FOLLOW_TRAJ" and t > start)
    series = [np.array(sorted(battery[k])) for k in sorted(battery)]
    lo = max(start, *(s[0, 0] for s in series))
    hi = min(end, *(s[-1, 0] for s in series))
    grid = np.arange(lo, hi, 1_000_000)
    power = np.column_stack([np.interp(grid, s[:, 0], s[:, 1]) for s in series])
    seg = np.array([v for t, v in tensions if start <= t <= end])
    return {
        "avg_tension_variance_n2": float(np.var(seg, axis=1).mean()),
        "avg_individual_power_w": float(power.mean()),
        "avg_total_power_w": float(power.sum(axis=1).mean()),
        "avg_power_std_w": float(power.std(axis=1).mean()),
    }


def test_proposed_controller_spends_energy_more_evenly(flights):
    ldp_log, base_log = flights["ldp"][1], flights["baseline"][1]
    ldp, base = (report_for(str(p), False, 0.02).figures for p in (ldp_log, base_log))
    for path, figures in ((ldp_log, ldp), (base_log, base)):
        independent = _independent_figures(path)
        for key in ENERGY_KEYS:
            assert getattr(figures, key) == pytest.approx(independent[key], rel=0.01), key
    # the paper: 0.0076 vs 0.2092 N²; 6.0 vs 7.6 W; 756.7 vs 765.8 W
    assert ldp.avg_tension_variance_n2 < 0.5 * base.avg_tension_variance_n2
    # The power std across vehicles (Table 5's spread) was 16-74 % lower with ldp in quiet
    # real-time runs (closing notes; 29 % here); in real time under the suite's load, stalls
    # added a few watts to both, and it was held only to 1.15 × the baseline's.
    assert ldp.avg_power_std_w < base.avg_power_std_w
    # Total power is the same to within the flights' noise in the mock (closing notes): no
    # more than 1 % above the baseline.
    assert ldp.avg_total_power_w <= 1.01 * base.avg_total_power_w
    assert 150.0 < ldp.avg_individual_power_w < 250.0  # of the order of Table 5's 189 W
