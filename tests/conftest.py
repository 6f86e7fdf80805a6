"""Shared fixtures: solved paper plans (solved once per session and worker), and the PX4
SITL build the `px4` tests fly (named by GROUNDSTATION_PX4); the longest tests first; the
hypothesis profile."""

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from groundstation.planning.mission import load_mission
from groundstation.planning.planner import Planner
from groundstation.sitl.px4 import ENV_PX4, Px4Build

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

# No test's verdict is its speed (benchmarks/ measure that): no per-example deadline and no
# check of how fast examples are drawn, both on the wall clock a loaded machine stretches.
settings.register_profile(
    "groundstation", deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("groundstation")


def pytest_collection_modifyitems(config, items):
    """The tests marked `wall_s(N)` (about N s each) first, the longest first, the rest in
    their own order: xdist hands the two workers their tests in this order, so the long
    flights start at once and the short tests fill the end, where both workers then finish
    together (collected last, the longest flights ran alone on a worker for the last
    minute). The order is the same in every worker, as xdist requires."""
    items.sort(key=_wall_s, reverse=True)  # stable: equal marks keep their order


def _wall_s(item) -> float:
    mark = item.get_closest_marker("wall_s")
    return float(mark.args[0]) if mark else 0.0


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


@pytest.fixture(scope="session")
def px4_build() -> Px4Build:
    """The PX4 SITL build in $GROUNDSTATION_PX4; without the variable the test is skipped,
    with it a wrong path is an error (CI sets it and must fly PX4)."""
    if not os.environ.get(ENV_PX4):
        pytest.skip(
            f"PX4 SITL tests need a PX4 SITL build: set {ENV_PX4}=DIR (a folder with bin/px4 "
            "and etc/, e.g. ../shared/px4-sitl); .ci/run sets it"
        )
    return Px4Build.find()
