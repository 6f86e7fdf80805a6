"""The plans the operator can pick on the ground: every `*.plan.json` in a directory, each
loaded and re-checked as a flight would load it; one that fails is listed as refused, with
the reason (the node, the quantity and its limit), and cannot be flown."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from groundstation.planning.planfile import PlanError, load_plan
from groundstation.tomlfile import is_finite_number

DEFAULT_PLANS_DIR = Path(__file__).resolve().parents[2] / "missions" / "plans"


@dataclass(frozen=True)
class PlanChoice:
    """One plan file: its mission name, duration (s) and summary (the planner's figures), or
    why it is refused (`refused` not empty)."""

    path: Path
    mission: str
    duration_s: float
    summary: dict = field(default_factory=dict)
    refused: str = ""

    def describe(self) -> str:
        if self.refused:
            return f"REFUSED: {self.refused}"
        s = {k: v for k, v in self.summary.items() if is_finite_number(v) or k == "active_bounds"}
        parts = [f"{self.duration_s:.1f} s"]
        if "max_tilt_deg" in s:
            parts.append(f"tilt {s['max_tilt_deg']:.1f}°")
        if "tension_min_n" in s and "tension_max_n" in s:
            parts.append(f"T {s['tension_min_n']:.2f}–{s['tension_max_n']:.2f} N")
        if isinstance(s.get("active_bounds"), list) and s["active_bounds"]:
            parts.append(f"active: {', '.join(map(str, s['active_bounds']))}")
        return ", ".join(parts)


def read_choice(path: Path) -> PlanChoice:
    """A plan file as the picker lists it: loaded and re-checked, or refused with the reason."""
    try:
        plan = load_plan(path)
    except PlanError as exc:
        reason = str(exc).removeprefix(f"{path}: ").removeprefix("refused, ")
        return PlanChoice(path, path.name.removesuffix(".plan.json"), float("nan"), refused=reason)
    return PlanChoice(path, plan.mission_name, plan.duration_s, dict(plan.summary))


def list_plans(directory: Path = DEFAULT_PLANS_DIR) -> tuple[PlanChoice, ...]:
    return tuple(read_choice(p) for p in sorted(Path(directory).glob("*.plan.json")))
