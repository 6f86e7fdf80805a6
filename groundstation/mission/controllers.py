"""The session's payload controllers: the plan's and the hover's, built once before the
ticks start and placed where each phase flies them, and a re-plan's."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.control import Controller, controller_for_plan, hover_controller
from groundstation.control.command import InputLimits
from groundstation.control.feedback import NeighbouringFeedback
from groundstation.mission.config import RunnerConfig
from groundstation.mission.goto import Replan
from groundstation.model import PayloadParams
from groundstation.planning.planfile import Plan

Origin = tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class FlightControllers:
    """The plan's controller and the steady hover's, both at the origin; see :meth:`build`."""

    plan: Plan
    config: RunnerConfig
    params: PayloadParams
    plan_zero: Controller
    hover_zero: Controller

    @classmethod
    def build(cls, plan: Plan, config: RunnerConfig, params: PayloadParams) -> FlightControllers:
        """Sweep both (seconds of CPU: run it off the loop)."""
        c = config
        ctrl = controller_for_plan(plan, c.controller, weights=c.weight_set, response=c.response)  # type: ignore[arg-type]
        hover = hover_controller(
            params, (0.0, 0.0, 0.0), plan.tension_min_n, weights=c.weight_set, response=c.response
        )
        return cls(plan, config, params, ctrl, hover)

    def hover_at(self, point_ned_m: Origin) -> Controller:
        return self.hover_zero.with_origin(point_ned_m)

    def plan_at(self, origin_ned_m: Origin) -> Controller:
        """The plan's controller with the mission's frame at `origin_ned_m`."""
        if hasattr(self.plan_zero, "with_origin"):
            return self.plan_zero.with_origin(origin_ned_m)
        return controller_for_plan(
            self.plan,
            self.config.controller,
            weights=self.config.weight_set,
            origin_ned_m=origin_ned_m,
            response=self.config.response,
        )  # type: ignore[arg-type]

    def for_replan(self, replan: Replan, origin_ned_m: Origin) -> Controller:
        """The session's controller kind for a re-plan: the worker's gains for the proposed
        one, the baseline's own for the baseline."""
        c = self.config
        if c.controller == "ldp":
            limits = InputLimits.for_params(self.params, self.plan.tension_min_n)
            return NeighbouringFeedback(replan.answer.table, limits, origin_ned_m)
        return controller_for_plan(
            replan.answer.plan,
            c.controller,
            weights=c.weight_set,
            origin_ned_m=origin_ned_m,
            response=c.response,
        )  # type: ignore[arg-type]
