"""Whole flights against the mock, in real time, through the operator's code path.

Each scenario flies once and asserts everything it shows. Bounds stated here:
payload tracking error over FOLLOW_TRAJ (max, rms) ≤ (0.5, 0.3) m with ldp, (0.7, 0.45) m with
the baseline;
SAFETY within the 0.5 s link timeout plus two control ticks of a vehicle's last message.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main as groundstation_main
from groundstation.fleet.config import load_fleet
from groundstation.mission.flight import fly_mock
from groundstation.mission.machine import State
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.mission.runner import RunnerConfig
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
TRACKING_BOUNDS_M = {"ldp": (0.5, 0.3), "baseline": (0.7, 0.45)}  # (max, rms)
PERIOD_S = 1 / 50


def _fly(controller="ldp", faults=(), apply_params=True):
    """Fly the default script; returns (result, records, final mock truth)."""
    config = load_fleet(FLEET)
    plan = load_plan(PLAN, config.model)
    records: list = []
    with MockProcess(faults=list(faults)) as mock:
        result = asyncio.run(
            fly_mock(
                mock,
                config,
                plan,
                load_script(None),
                RunnerConfig(controller=controller),
                [records.append],
                apply_params,
            )
        )
        truth = _settled_truth(mock)
    return result, records, truth


def _settled_truth(mock, timeout_s=20.0):
    """Truth once every vehicle is disarmed (a lost one lands by PX4's own failsafe)."""
    deadline = time.monotonic() + timeout_s
    truth = mock.truth()
    while any(v["armed"] for v in truth["vehicles"]) and time.monotonic() < deadline:
        time.sleep(0.25)
        truth = mock.truth()
    return truth


def _transitions(records):
    return [
        r.outcome.after
        for r in records
        if isinstance(r, MissionEvent) and r.kind is EventKind.TRANSITION
    ]


def _all_down_and_disarmed(truth):
    assert not any(v["armed"] for v in truth["vehicles"]), truth["vehicles"]
    assert all(v["pos_ned_m"][2] > -0.05 for v in truth["vehicles"]), "a vehicle is not down"


@pytest.mark.timeout(150)
@pytest.mark.parametrize("controller", ["ldp", "baseline"])
def test_hardware_mission_end_to_end(controller):
    result, records, truth = _fly(controller)
    assert result.ok, result
    assert _transitions(records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]
    assert result.preflight.ok and len(result.preflight.checks) == 7
    follow = [r for r in records if isinstance(r, TickRecord) and r.state is State.FOLLOW_TRAJ]
    assert follow[-1].plan_time_s >= 10.5 - PERIOD_S  # the whole 10.5 s plan ...
    assert len(follow) > 0.85 * 10.5 * 50  # ... at 50 Hz (late ticks are skipped, not burst)
    errors = np.array([r.command.position_error_m for r in follow])
    max_bound, rms_bound = TRACKING_BOUNDS_M[controller]
    assert errors.max() <= max_bound, errors.max()
    assert np.sqrt(np.mean(errors**2)) <= rms_bound
    assert result.max_tracking_error_m == pytest.approx(errors.max())
    # the payload got to B and back: A + [1.5, 1.8, -0.9] within 0.45 m at some point
    origin = follow[0].command.x_ref[0:3]
    pos = np.array([r.snapshot.payload.pos_ned_m for r in follow])
    b_ned = origin + np.array([1.5, 1.8, -0.9])
    assert np.min(np.linalg.norm(pos - b_ned, axis=1)) < 0.45
    assert np.linalg.norm(pos[-1] - origin) < 0.45
    _all_down_and_disarmed(truth)
    assert truth["payload"]["pos_ned_m"][2] > -0.2  # resting on the ground


@pytest.mark.timeout(150)
def test_link_cut_in_follow_enters_safety_and_everyone_lands(capsys):
    rc = groundstation_main(
        [
            "fly",
            "--headless",
            "--mock",
            "--plan",
            str(PLAN),
            "--mock-fault",
            "link-loss:vehicle=2,at=FOLLOW_TRAJ+1.5",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 1
    assert "FOLLOW_TRAJ → SAFETY" in out and "LINK_LOST" in out and "vehicle2" in out
    assert "unreachable (left to PX4's offboard-loss Land): vehicle2" in out


@pytest.mark.timeout(150)
def test_link_cut_reaction_time_and_landing():
    result, records, truth = _fly(faults=["link-loss:vehicle=2,at=FOLLOW_TRAJ+1.5"])
    assert not result.ok and result.unreachable == ("vehicle2",)
    first_safety = next(r for r in records if isinstance(r, TickRecord) and r.state is State.SAFETY)
    v2 = first_safety.snapshot.vehicles[1]
    # SAFETY began this long after the last message vehicle 2 sent before the cut
    reaction_s = v2.heard_age_s
    assert 0.5 <= reaction_s <= 0.5 + 2 * PERIOD_S, reaction_s
    assert _transitions(records)[-2:] == [State.SAFETY, State.GROUND]
    _all_down_and_disarmed(truth)
    lost = truth["vehicles"][1]
    assert lost["mode"] == "LAND"  # PX4 offboard-loss action COM_OBL_RC_ACT = 4


@pytest.mark.timeout(60)
def test_refused_arming_leaves_nobody_armed():
    result, records, truth = _fly(faults=["arm-refuse:vehicle=3"])
    assert not result.ok and result.final_state is State.GROUND
    assert "vehicle3" in result.reason and "arm" in result.reason
    assert State.HOVER not in _transitions(records)
    assert not any(v["armed"] for v in truth["vehicles"])
    assert all(v["pos_ned_m"][2] > -0.05 for v in truth["vehicles"])


@pytest.mark.timeout(120)
def test_low_battery_enters_safety():
    result, records, truth = _fly(faults=["battery-low:vehicle=1,value=0.1,at=HOVER+1"])
    assert not result.ok and "battery" in result.safety_reasons[0]
    assert State.SAFETY in _transitions(records)
    assert State.FOLLOW_TRAJ not in _transitions(records)  # before the script's FOLLOW
    _all_down_and_disarmed(truth)


@pytest.mark.timeout(120)
def test_stale_payload_estimate_enters_safety():
    result, records, truth = _fly(faults=["link-loss:vehicle=100,at=FOLLOW_TRAJ+1"])
    assert not result.ok and "payload estimate" in result.safety_reasons[0]
    assert _transitions(records)[-2:] == [State.SAFETY, State.GROUND]
    _all_down_and_disarmed(truth)


@pytest.mark.timeout(60)
def test_parameter_mismatch_refuses_take_off():
    result, records, truth = _fly(apply_params=False)
    assert not result.ok and result.final_state is State.GROUND
    assert result.preflight.first_failure.name == "parameters"
    assert "COM_OBL_RC_ACT" in result.reason and "MISMATCH" in result.reason
    assert _transitions(records) == []
    assert not any(v["armed"] for v in truth["vehicles"])


def test_invalid_plan_is_refused_before_anything_connects(tmp_path, capsys):
    doc = json.loads(PLAN.read_text())
    doc["model"]["params"]["cable_length_m"] = 3.0  # hash no longer matches
    bad = tmp_path / "bad.plan.json"
    bad.write_text(json.dumps(doc))
    rc = groundstation_main(["fly", "--headless", "--mock", "--plan", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "model.hash does not match" in err and "nothing armed" in err
