"""GOTO's one re-plan: when it is stale, and which solve of its GOTO an answer is (the worker
injected by spec: no process, no solve)."""

from __future__ import annotations

from pathlib import Path
from unittest import mock

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from groundstation.control.replanner import ReplanAnswer, Replanner
from groundstation.mission.goto import (
    STALE_POSITION_M,
    STALE_SPEED_MPS,
    GotoPlanner,
    Replan,
)
from groundstation.planning.mission import load_mission

ROOT = Path(__file__).resolve().parents[1]
START = np.zeros(12)


@given(
    off_m=st.floats(0.0, 1.0),
    speed_mps=st.floats(0.0, 1.0),
    direction=st.sampled_from([0, 1, 2]),
)
def test_a_re_plan_is_stale_once_the_payload_is_off_its_start_or_moving(
    off_m, speed_mps, direction
):
    now = START.copy()
    now[direction] += off_m
    now[6 + direction] = speed_mps
    stale = Replan("C", np.zeros(3), START).staleness(now)
    assert bool(stale) == (off_m > STALE_POSITION_M or speed_mps > STALE_SPEED_MPS)
    if stale:
        assert f"{off_m:.2f} m from its start" in stale and f"{speed_mps:.2f} m/s" in stale


def test_an_answer_keeps_its_solve_and_a_stale_one_is_dropped_at_follow():
    planner = GotoPlanner(load_mission(ROOT / "missions" / "goto-demo.toml"), "paper", 5.0)
    worker = mock.create_autospec(Replanner, instance=True)
    worker.check_ready.return_value = True
    planner._replanner = worker
    assert planner.goto_refusal("C") == ""
    assert planner.request("C", START, np.ones(4), np.zeros(3), solve=2) == ""
    assert planner.status == "pending" and planner.goto_refusal("C") == "re-plan to C under way"
    worker.poll.return_value = ReplanAnswer(1, True, "", False, 0.9)
    done = planner.poll()
    assert done.solve == 2 and done.to == "C" and planner.status == "ready"
    moved = START.copy()
    moved[1] = STALE_POSITION_M + 0.01
    refusal = planner.check_follow(moved)
    assert refusal.startswith("re-plan to C dropped: the payload is 0.16 m from its start")
    assert refusal.endswith("; GOTO again") and planner.current is None
