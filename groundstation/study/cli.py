"""`groundstation study STUDY.toml [--scheduler ADDRESS | --workers N] [--out DIR]`."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TextIO

from groundstation.sim.settings import Bound, SettingError, check_output_dir

WORKERS = Bound(1, 256, integer=True)


def machine_cores() -> int:
    return len(os.sched_getaffinity(0))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="study file (.toml, see studies/README.md)")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the Dask cluster of this scheduler ([tcp://]HOST:PORT); "
        "default: a local cluster",
    )
    parser.add_argument(
        "--workers",
        type=WORKERS.flag(),
        help=f"worker processes of the local cluster ({WORKERS.describe()}; default: this "
        f"machine's {machine_cores()} cores)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="directory for runs.csv, summary.md and the plots (default: out/<study name>)",
    )


class ProgressBar:
    """Flights done of all on a stream: redrawn in place on a terminal, else a line per 10 %."""

    def __init__(self, stream: TextIO, width: int = 30) -> None:
        self.stream, self.width = stream, width
        self.t0 = time.monotonic()
        self._shown = -1

    def __call__(self, done: int, total: int) -> None:
        tty = self.stream.isatty()
        tenth = 10 * done // total
        if not tty and tenth == self._shown:
            return
        self._shown = tenth
        filled = self.width * done // total
        bar = "#" * filled + "." * (self.width - filled)
        line = f"[{bar}] {done}/{total} flights, {time.monotonic() - self.t0:.0f} s"
        end = "\n" if not tty or done == total else ""
        self.stream.write(("\r" if tty else "") + line + end)
        self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from groundstation.study.spec import StudyError, load_study

    try:
        study = load_study(args.study)
        if args.scheduler is not None and args.workers is not None:
            raise SettingError("--workers sizes the local cluster; it cannot go with --scheduler")
        if args.scheduler is not None:
            from groundstation.study.schedule import check_scheduler_address

            check_scheduler_address(args.scheduler)
        out = args.out if args.out is not None else Path("out") / Path(args.study).stem
        check_output_dir(out, "--out")
    except (StudyError, SettingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # Dask is imported only once the input is known good (it takes a second).
    from groundstation.study.results import write_results
    from groundstation.study.schedule import (
        SchedulerUnreachable,
        StudyRunError,
        chunks,
        dask_client,
        run_study,
    )

    workers = args.workers or machine_cores()
    where = args.scheduler or f"a local cluster of {workers} worker processes"
    print(
        f"study {Path(args.study).stem}: {len(study.cells())} combinations × {study.seeds} "
        f"seeds = {study.runs} flights in {len(chunks(study))} tasks on {where}"
    )
    t0 = time.monotonic()
    try:
        with dask_client(args.scheduler, workers) as client:
            rows = run_study(study, client, ProgressBar(sys.stderr))
    except SchedulerUnreachable as exc:
        print(f"error: --scheduler {exc}", file=sys.stderr)
        return 2
    except StudyRunError as exc:
        print(f"error: {exc}; no results written", file=sys.stderr)
        return 1
    paths = write_results(study, rows, out)
    print(f"{study.runs} flights in {time.monotonic() - t0:.1f} s")
    for path in paths:
        print(f"wrote {path}")
    return 0
