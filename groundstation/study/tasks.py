"""The work of a study as pure functions a Dask worker runs: plan a mission, build a
controller, fly a chunk of seeds of one cell (batched, see :func:`simulate_batch`).

A flight depends only on its plan, controller, cell, simulation settings and seed, so a row
is the same whichever worker flies it and whichever seeds share its chunk's batch up to
round-off; with the chunks fixed by the study file it is the same to the bit.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import astuple, dataclass, fields

import numpy as np

from groundstation.control.command import Controller
from groundstation.control.factory import controller_for_plan, reference_of
from groundstation.model import model_for
from groundstation.planning.mission import Mission
from groundstation.planning.planfile import Plan
from groundstation.planning.planner import Planner
from groundstation.sim.closed_loop import SimConfig, simulate_batch
from groundstation.sim.disturbance import Drag, Gust
from groundstation.sim.metrics import RunMetrics, batch_metrics
from groundstation.study.spec import Cell, SimSettings


@dataclass(frozen=True)
class RunRow:
    """One flight of a study: its cell, its seed and its figures."""

    cell: Cell
    seed: int
    metrics: RunMetrics

    @staticmethod
    def columns() -> tuple[str, ...]:
        return (
            *(f.name for f in fields(Cell)),
            "seed",
            *(f.name for f in fields(RunMetrics)),
        )

    def values(self) -> tuple:
        return (*astuple(self.cell), self.seed, *astuple(self.metrics))


def plan_mission(mission: Mission) -> Plan:
    """The optimal plan of a mission (PlanningError if the solver fails)."""
    return Planner(mission).solve().plan


def build_controller(plan: Plan, controller: str, reference: str, sim: SimSettings) -> Controller:
    """The controller a cell flies, with the study's weights and gain law."""
    return controller_for_plan(
        plan,
        controller,
        reference,
        weights=sim.weights,
        law=sim.gains,
        terminal_weight=sim.terminal_weight,
    )


def sim_config(sim: SimSettings, cell: Cell) -> SimConfig:
    hold = cell.gust_hold_s or None  # 0: redrawn every integration step
    return SimConfig(
        rate_hz=sim.rate_hz,
        control_hz=sim.control_hz,
        gust=Gust(cell.gust_sigma_mps, hold),
        drag=Drag(),
    )


def fly_chunk(
    plan: Plan, controller: Controller, cell: Cell, sim: SimSettings, seeds: Sequence[int]
) -> list[RunRow]:
    """The flights of `seeds` in one cell, integrated together, in seed order."""
    # A worker hands one controller object to every task it runs; the baseline's warm start
    # belongs to one batch of flights, so each task flies its own copy.
    own = copy.copy(controller)
    batch = simulate_batch(
        model_for(plan.params),
        own,
        reference_of(plan, cell.reference),
        sim_config(sim, cell),
        [np.random.default_rng(s) for s in seeds],
    )
    return [RunRow(cell, s, m) for s, m in zip(seeds, batch_metrics(batch), strict=True)]
