"""Flights of the hardware mission in simulated time, for the `test_simtime_*` modules.

The same fleet file, plan and default script the real-time mock flights use
(`tests/test_fly_mock.py`), flown by :func:`groundstation.simtime.flight.fly_simulated`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.mission.script import load_script, parse_script
from groundstation.simtime.flight import SimFlight, fly_simulated, load_inputs

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
PERIOD_S = 1 / 50
# payload tracking error over the hardware mission's FOLLOW_TRAJ, (max, rms) m: every flight
# of it is held to these, with either controller, in simulated time and in real time
TRACKING_BOUNDS_M = {"ldp": (0.4, 0.15), "baseline": (0.4, 0.15)}


def fly(
    script: str | None = None, plan_path: Path = PLAN, fleet_path: Path = FLEET, **kwargs
) -> SimFlight:
    """Fly `script` (default: the default script) of `plan_path` (default: the hardware
    plan) on `fleet_path`'s fleet (default: the project's four) in simulated time."""
    config, plan = load_inputs(fleet_path, plan_path)
    steps = parse_script(script, "test script") if script else load_script(None)
    return fly_simulated(config, plan, steps, **kwargs)


def fly_recorded(
    log_dir: Path,
    script: str | None = None,
    plan_path: Path = PLAN,
    runner_config: RunnerConfig | None = None,
    fleet_path: Path = FLEET,
    **kwargs,
) -> tuple[SimFlight, Path]:
    """:func:`fly`, recorded into a new log in `log_dir` as the flight software records it
    (the runner watching the recorder); returns the flight and the log's path."""
    config, plan = load_inputs(fleet_path, plan_path)
    controller = (runner_config or RunnerConfig()).controller
    recorder, listener = open_flight_log(log_dir, plan, plan_path, controller, config, 50.0)
    try:
        flight = fly(
            script,
            plan_path,
            fleet_path,
            runner_config=runner_config,
            listeners=[listener],
            recorder=recorder,
            **kwargs,
        )
    finally:
        recorder.close()
    return flight, recorder.path


def transitions(records) -> list[State]:
    return [
        r.outcome.after
        for r in records
        if isinstance(r, MissionEvent) and r.kind is EventKind.TRANSITION
    ]


def ticks(records, state: State | None = None) -> list[TickRecord]:
    return [r for r in records if isinstance(r, TickRecord) and (state is None or r.state is state)]


def events(records, kind: EventKind | None = None, containing: str = "") -> list[MissionEvent]:
    return [
        r
        for r in records
        if isinstance(r, MissionEvent) and (kind is None or r.kind is kind) and containing in r.text
    ]


def first_event(records, containing: str, kind: EventKind | None = None) -> MissionEvent:
    found = events(records, kind, containing)
    assert found, f"no event containing {containing!r}"
    return found[0]


def assert_all_down_and_disarmed(truth: dict) -> None:
    assert not any(v["armed"] for v in truth["vehicles"]), truth["vehicles"]
    assert all(v["pos_ned_m"][2] > -0.05 for v in truth["vehicles"]), "a vehicle is not down"
    assert all(np.linalg.norm(v["vel_ned_mps"]) < 0.05 for v in truth["vehicles"])
