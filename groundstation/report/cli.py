"""`groundstation report LOG [--compare LOG2] [--out DIR] [--json] [--whole-flight]`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation.flagtypes import number_in
from groundstation.flightlog import schemas as s
from groundstation.flightlog.reader import FlightLogError, read_flight
from groundstation.report.energy import EnergyReport, ReportError, analyse
from groundstation.report.render import json_object, text_table, write_report

# The report decodes only what it uses; vehicle telemetry and setpoints are skipped.
REPORT_SCHEMAS = frozenset({s.BATTERY, s.CABLE_COMMAND, s.STATE_TRANSITION, s.FLOWN_PLAN})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="flight log (.mcap)")
    parser.add_argument("--compare", metavar="LOG2", help="second flight, shown side by side")
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="directory for report.md, report.html and the PNGs "
        "(default: <log dir>/<log name>_report)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object, no table")
    parser.add_argument(
        "--whole-flight",
        action="store_true",
        help="report the whole flight instead of the FOLLOW_TRAJ segment",
    )
    parser.add_argument(
        "--grid-dt",
        type=number_in(1e-3, 10.0, "s"),
        default=0.02,
        metavar="S",
        help="step of the common time grid the batteries are resampled onto (default 0.02 s)",
    )


def report_for(path: str, whole_flight: bool, grid_dt_s: float) -> EnergyReport:
    """Read and analyse one log (FlightLogError/ReportError name the file)."""
    return analyse(read_flight(path, REPORT_SCHEMAS), whole_flight, grid_dt_s)


def _default_out(log: Path, other: Path | None) -> Path:
    name = log.stem if other is None else f"{log.stem}_vs_{other.stem}"
    return log.parent / f"{name}_report"


def run(args: argparse.Namespace) -> int:
    paths = [args.log] + ([args.compare] if args.compare else [])
    other = Path(args.compare) if args.compare else None
    out_dir = Path(args.out) if args.out else _default_out(Path(args.log), other)
    try:
        if out_dir.exists() and not out_dir.is_dir():
            flag = "--out" if args.out else "the default output"
            raise ReportError(f"{flag} {out_dir}: exists and is not a directory")
        reports = [report_for(p, args.whole_flight, args.grid_dt) for p in paths]
        written = write_report(reports, out_dir)
    except (FlightLogError, ReportError) as exc:
        print(f"groundstation report: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"groundstation report: error: {out_dir}: cannot write: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(json_object(reports), indent=2))
    else:
        print(text_table(reports), end="")
        print(f"\nwritten: {', '.join(str(p) for p in written)}")
    return 0
