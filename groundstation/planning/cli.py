"""`groundstation plan MISSION [-o PLAN] [--json] [--min-time] [--warm PLAN]
[--from-state STATE.json [--to WAYPOINT] [--duration S]]`."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from groundstation.planning.mission import Mission, MissionError, load_mission
from groundstation.planning.planfile import (
    SCHEMA,
    Plan,
    PlanError,
    load_plan,
    read_plan_document,
    save_plan,
)
from groundstation.planning.planner import Planner, PlanningError, PlanOutcome, segment_mission
from groundstation.planning.state import StateError, load_state


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission file (.toml)")
    parser.add_argument(
        "-o",
        "--output",
        help="plan file to write (default missions/plans/<mission file stem>.plan.json)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--min-time",
        action="store_true",
        help="find the shortest feasible mission time and plan at it",
    )
    parser.add_argument("--warm", metavar="PLAN", help="warm-start from a previous plan file")
    parser.add_argument(
        "--from-state",
        metavar="STATE",
        help="plan one segment from this measured payload state (JSON, missions/README.md)",
    )
    parser.add_argument(
        "--to",
        metavar="WAYPOINT",
        help="with --from-state: the waypoint to end at rest on (default: the mission's last)",
    )
    parser.add_argument(
        "--duration",
        metavar="S",
        type=float,
        help="with --from-state: the segment's duration, (0, 600] s (default: the distance at "
        "the mission's mean speed, at least 2 s)",
    )


def report_of(outcome: PlanOutcome) -> dict:
    s, solver = outcome.plan.summary, outcome.plan.solver
    return {
        "mission": outcome.plan.mission_name,
        "status": solver["status"],
        "initial_cost_n2": solver["initial_cost_n2"],
        "optimal_cost_n2": solver["cost_n2"],
        "solve_time_s": solver["solve_time_s"],
        "iterations": solver["iterations"],
        "nodes": solver["nodes"],
        "duration_s": outcome.plan.duration_s,
        "max_roll_deg": s["max_roll_deg"],
        "max_pitch_deg": s["max_pitch_deg"],
        "max_tilt_deg": s["max_tilt_deg"],
        "tension_min_n": s["tension_min_n"],
        "tension_max_n": s["tension_max_n"],
        "active_bounds": s["active_bounds"],
        "sector_bound_active": s["sector_bound_active"],
        "min_sigma_ratio": s["min_sigma_ratio"],
    }


def _print_table(report: dict) -> None:
    rows = [
        ("mission", report["mission"]),
        ("status", report["status"]),
        ("duration", f"{report['duration_s']:.3f} s on {report['nodes']} nodes"),
        ("initial-guess cost", f"{report['initial_cost_n2']:.6g} N²"),
        ("optimal cost", f"{report['optimal_cost_n2']:.3e} N²"),
        ("max |roll|, |pitch|", f"{report['max_roll_deg']:.2f}°, {report['max_pitch_deg']:.2f}°"),
        ("tension min / max", f"{report['tension_min_n']:.3f} / {report['tension_max_n']:.3f} N"),
        ("active bounds", ", ".join(report["active_bounds"]) or "none"),
        ("sector bound active", "yes" if report["sector_bound_active"] else "no"),
        ("min σ6/σ1 of E", f"{report['min_sigma_ratio']:.4f}"),
        ("iterations", str(report["iterations"])),
        ("solve time", f"{report['solve_time_s'] * 1e3:.1f} ms"),
    ]
    if "min_time_s" in report:
        rows += [
            ("minimum time", f"{report['min_time_s']:.3f} s"),
            (
                "first bounds to bind",
                f"{', '.join(report['binding'])} (at {report['first_binding_time_s']:.3f} s)",
            ),
        ]
    if "plan_file" in report:
        rows.append(("plan file", report["plan_file"]))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def output_path(args: argparse.Namespace) -> Path:
    """Where the plan goes: `-o`, or named after the mission file's own stem (never a field
    inside it). Refused before any solve if writing there would clobber something else."""
    suffix = "-from-state" if args.from_state else "-min-time" if args.min_time else ""
    out = (
        Path(args.output)
        if args.output
        else Path("missions/plans") / f"{Path(args.mission).stem}{suffix}.plan.json"
    )
    flag = "-o" if args.output else "the default output"
    if out.is_dir():
        raise PlanError(f"{flag} {out}: is a directory; allowed a plan file path (*.plan.json)")
    if out.exists():
        if out.resolve() == Path(args.mission).resolve():
            raise PlanError(f"{flag} {out}: is the mission file itself; refusing to overwrite it")
        try:
            doc = read_plan_document(out)
        except PlanError:
            doc = None
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise PlanError(
                f"{flag} {out}: exists and is not a plan file; refusing to overwrite it"
            )
    parent = next(p for p in out.absolute().parents if p.exists())
    if not parent.is_dir():
        raise PlanError(f"{flag} {out}: {parent} is not a directory")
    if not os.access(parent, os.W_OK):
        raise PlanError(f"{flag} {out}: {parent} is not writable")
    return out


def _warm_plan(path: str, mission: Mission) -> Plan:
    """The --warm plan, loaded and re-checked like any plan; refusals name the flag."""
    try:
        return load_plan(path, expected=mission.params)
    except PlanError as exc:
        raise PlanError(f"--warm {exc}") from exc


def run(args: argparse.Namespace) -> int:
    try:
        mission = load_mission(args.mission)
        out = output_path(args)
        _check_from_state_flags(args)
        warm = _warm_plan(args.warm, mission) if args.warm else None
        if args.from_state:
            state = load_state(args.from_state, mission)
            mission = segment_mission(mission, state, args.to, args.duration)
            outcome = Planner(mission).solve_from(mission, state)
            extra = {}
        elif args.min_time:
            found = Planner(mission).min_time()
            outcome = found.plan
            extra = {
                "min_time_s": found.min_time_s,
                "binding": found.binding,
                "first_binding_time_s": found.first_binding_time_s,
                "binding_at_min_time": found.binding_at_min_time,
            }
        else:
            outcome = Planner(mission).solve(warm=warm)
            extra = {}
    except (MissionError, PlanError, StateError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except PlanningError as exc:
        if args.json:
            print(json.dumps({"status": exc.report.get("status"), "error": str(exc), **exc.report}))
        print(f"error: {exc}; no plan written", file=sys.stderr)
        return 1
    try:
        save_plan(outcome.plan, out)
    except OSError as exc:
        print(
            f"error: {out}: cannot write the plan: {exc.strerror}; no plan written", file=sys.stderr
        )
        return 2
    report = report_of(outcome) | extra | {"plan_file": str(out)}
    if args.json:
        print(json.dumps(report))
    else:
        _print_table(report)
    return 0


class UsageError(ValueError):
    """Flags that do not go together or a flag value out of range."""


def _check_from_state_flags(args: argparse.Namespace) -> None:
    if not args.from_state:
        for flag, value in (("--to", args.to), ("--duration", args.duration)):
            if value is not None:
                raise UsageError(f"{flag} needs --from-state")
        return
    for flag, value in (("--min-time", args.min_time), ("--warm", args.warm)):
        if value:
            raise UsageError(f"{flag} does not go with --from-state")
    if args.duration is not None and not 0.0 < args.duration <= 600.0:
        raise UsageError(f"--duration {args.duration:g}: allowed (0, 600] s")
