"""Missions that do not start at the origin fly like the hardware mission: waypoints are flown
relative to the plan's first one, so FOLLOW_TRAJ starts at the hover point it takes over
from (no step in the reference) and tracks within the hardware mission's bounds."""

from __future__ import annotations

import asyncio
import subprocess
import sys

import numpy as np
import pytest

from groundstation.fleet.config import load_fleet
from groundstation.fly.assembly import fly_mock
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.records import EventKind, MissionEvent, TickRecord
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan

from .simtime_support import TRACKING_BOUNDS_M
from .test_fly_mock import FLEET, ROOT

MISSION = """\
name = "{name}"
start = "A"

[waypoints]
A = {a}
B = {b}

[[segments]]
to = "B"
duration_s = 6.0
"""


# It plans each mission itself (IPOPT in a subprocess, a core for tens of seconds); beside
# another worker's flights its own ended in SAFETY twice in two runs (the ground station's
# control tick 530 ms and 618 ms late)
@pytest.mark.alone
@pytest.mark.timeout(200)
@pytest.mark.parametrize(
    ("a", "b"),
    [([0.0, 0.0, -1.0], [2.0, 1.5, -1.6]), ([2.0, -1.0, 0.0], [3.0, 0.5, -0.6])],
    ids=["from-0-0-minus1", "from-2-minus1-0"],
)
def test_a_mission_away_from_the_origin_flies_from_the_hover_point(a, b, tmp_path):
    name = "offset"
    mission = tmp_path / f"{name}.toml"
    mission.write_text(MISSION.format(name=name, a=a, b=b))
    plan_path = tmp_path / "offset.plan.json"
    planned = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(mission), "-o", str(plan_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert planned.returncode == 0, planned.stderr
    config = load_fleet(FLEET)
    plan = load_plan(plan_path, config.model)
    assert np.allclose(plan.trajectory.x[0, 0:3], a, atol=1e-6)  # the plan keeps A as given
    records: list = []
    with MockProcess() as mock:
        result = asyncio.run(
            fly_mock(mock, config, plan, load_script(None), RunnerConfig(), [records.append])
        )
    assert result.ok, result
    follow = [r for r in records if isinstance(r, TickRecord) and r.state is State.FOLLOW_TRAJ]
    hover = [r for r in records if isinstance(r, TickRecord) and r.state is State.HOVER]
    held = hover[0].command.x_ref[0:3]  # the hold point the take-off ended at
    before = [r for r in hover if r.index < follow[0].index][-1]
    step_m = np.linalg.norm(follow[0].command.x_ref[0:3] - before.command.x_ref[0:3])
    assert step_m < 0.01, step_m  # the reference takes over where the hover was
    assert np.linalg.norm(before.command.x_ref[0:3] - held) < 1e-9
    errors = np.array([r.command.position_error_m for r in follow])
    max_bound, rms_bound = TRACKING_BOUNDS_M["ldp"]
    assert errors.max() <= max_bound and np.sqrt(np.mean(errors**2)) <= rms_bound, errors.max()
    end = follow[-1].command.x_ref[0:3]
    assert np.allclose(end - follow[0].command.x_ref[0:3], np.subtract(b, a), atol=0.02)
    (flown,) = [r for r in records if isinstance(r, MissionEvent) and r.kind is EventKind.PLAN]
    assert "from the hold point" in flown.text and not flown.plan.replanned
    assert np.allclose(flown.plan.first_reference_ned[0:3], held, atol=1e-9)
