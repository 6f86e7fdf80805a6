"""Tracking control: linearisation, Bryson's sweep, the neighbouring-feedback law (paper
case 1), the baseline hierarchical controller (case 2) and cable-force → vehicle setpoints.

The runner's interface: build a controller with :func:`controller_for_plan` (or
:func:`hover_controller`), call ``command(t_plan_s, x_measured)`` every tick and turn the
:class:`Command` into per-vehicle NED setpoints with :func:`setpoints_for`.
"""

from groundstation.control.baseline import BaselineController, BaselineGains
from groundstation.control.command import Command, Controller, InputLimits
from groundstation.control.factory import (
    controller_for_plan,
    hover_controller,
    reference_of,
)
from groundstation.control.feedback import NeighbouringFeedback
from groundstation.control.kinematics import (
    CableGeometry,
    VehicleSetpoints,
    setpoints_for,
    vehicle_setpoints,
)
from groundstation.control.sweep import GainSchedule, Weights, sweep

__all__ = [
    "BaselineController",
    "BaselineGains",
    "CableGeometry",
    "Command",
    "Controller",
    "GainSchedule",
    "InputLimits",
    "NeighbouringFeedback",
    "VehicleSetpoints",
    "Weights",
    "controller_for_plan",
    "hover_controller",
    "reference_of",
    "setpoints_for",
    "sweep",
    "vehicle_setpoints",
]
