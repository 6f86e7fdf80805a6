"""The plans the operator can pick on the ground: every `*.plan.json` in a directory, with the
figures of its summary, read without loading the trajectories."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_PLANS_DIR = Path(__file__).resolve().parents[2] / "missions" / "plans"


@dataclass(frozen=True)
class PlanChoice:
    """One plan file: its mission name, duration (s) and summary (the planner's figures)."""

    path: Path
    mission: str
    duration_s: float
    summary: dict = field(default_factory=dict)

    def describe(self) -> str:
        s = self.summary
        parts = [f"{self.duration_s:.1f} s"]
        if "max_tilt_deg" in s:
            parts.append(f"tilt {s['max_tilt_deg']:.1f}°")
        if "tension_min_n" in s and "tension_max_n" in s:
            parts.append(f"T {s['tension_min_n']:.2f}–{s['tension_max_n']:.2f} N")
        if s.get("active_bounds"):
            parts.append(f"active: {', '.join(map(str, s['active_bounds']))}")
        return ", ".join(parts)


def read_choice(path: Path) -> PlanChoice:
    """The header of a plan file; unreadable files are listed with the reason as mission."""
    try:
        doc = json.loads(path.read_text())
        segments = doc.get("segments") or []
        duration = max((float(s["t_end_s"]) for s in segments), default=float("nan"))
        return PlanChoice(
            path, str(doc.get("mission", path.stem)), duration, dict(doc.get("summary") or {})
        )
    except (OSError, ValueError, TypeError, KeyError) as exc:
        return PlanChoice(path, f"{path.name}: unreadable ({exc})", float("nan"))


def list_plans(directory: Path = DEFAULT_PLANS_DIR) -> tuple[PlanChoice, ...]:
    return tuple(read_choice(p) for p in sorted(Path(directory).glob("*.plan.json")))
