"""Shared fixtures: solved paper plans (solved once per session and worker)."""

from pathlib import Path

import pytest

from groundstation.planning.mission import load_mission
from groundstation.planning.planner import Planner

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.fixture(scope="session")
def missions_dir() -> Path:
    return MISSIONS


@pytest.fixture(scope="session")
def solved_paper_plans():
    """PlanOutcome for each paper case, keyed by final time (s)."""
    out = {}
    for tf, name in [(5.0, "paper-tf5"), (2.8, "paper-tf2.8"), (2.3, "paper-tf2.3")]:
        out[tf] = Planner(load_mission(MISSIONS / f"{name}.toml")).solve()
    return out
