"""The runner's configuration: control rate, controller, design, weights and phase timings."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation import px4
from groundstation.control.response import SectorResponse, design_response, design_weights
from groundstation.control.sweep import Weights

MAX_RATE_HZ = 100.0


@dataclass(frozen=True)
class RunnerConfig:
    """Control rate (Hz), controller kind, the model it is designed on (`design`: "paper",
    u realised at once; "vehicles", the vehicles as they fly, see control/response.py), the
    proposed controller's Q/R weight set (by default the design's), and the timings of the
    phases (s).

    Weights default to the design's own set: `paper` (Q = I, R = 3I, §IV.A.3) for the paper's
    design, `vehicles` for the vehicles'. The Bryson's-rule set of Appendix B
    (`bryson-rule`, the paper's hardware tuning) tracks position more tightly against the mock
    but, penalising sector-angle changes 60 times more, steers through tension differences:
    one flight of the hardware mission gave 0.82 N² tension variance against 0.03 N².
    """

    rate_hz: float = 50.0
    controller: str = "ldp"
    design: str = "paper"  # the model the controller is swept on (control/response.py)
    weights: str | None = None  # None: the design's own set ("paper", or "vehicles")
    prearm_stream_s: float = px4.OFFBOARD_PRESTREAM_S
    disarm_retry_s: float = 1.0
    land_escalation_s: float = 10.0  # after the descent's end: PX4's Land for who is still up
    replan: bool = False  # start the re-planner worker: GOTO in HOVER
    replan_deadline_s: float = 5.0  # a re-plan not answered by then is late: still hovering
    climb_timeout_s: float = 20.0  # after the climb: lift once at formation height, or this late
    settle_timeout_s: float = 5.0  # after the lift: HOVER once the payload settles, or this late
    landed_timeout_s: float = 40.0  # after that: report who is still armed, every this long

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"control rate {self.rate_hz} Hz: allowed [1, {MAX_RATE_HZ:g}]")
        design_response(self.design)  # a design or weight set that does not exist: refused
        Weights.named(self.weight_set, 1)

    @property
    def weight_set(self) -> str:
        return self.weights or design_weights(self.design)

    @property
    def response(self) -> SectorResponse | None:
        return design_response(self.design)
