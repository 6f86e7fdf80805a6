"""Running a study on a Dask cluster: a local one of the machine's cores, or one given.

The graph: each mission is planned once, each (plan, controller, reference) gets its
controller built once (the sweep), and each cell's seeds are flown in chunks of
`seeds_per_task` that depend on both. Rows come back in the study's order (cell, then seed)
whatever order the workers finish in.
"""

from __future__ import annotations

import logging
import re
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from distributed import Client, LocalCluster, as_completed

from groundstation.sim.settings import SettingError
from groundstation.study.spec import Cell, Study
from groundstation.study.tasks import RunRow, build_controller, fly_chunk, plan_mission

CONNECT_TIMEOUT_S = 10
_ADDRESS = re.compile(
    r"^(?:(?:tcp|tls|ws|wss)://)?(?P<host>\[[0-9a-fA-F:]+\]|[^\s:/]+):(?P<port>\d+)$"
)


class SchedulerUnreachable(RuntimeError):
    """No Dask scheduler answered at the address given."""


class StudyRunError(RuntimeError):
    """A study whose flights could not all be flown (a task failed, or the cluster)."""


def check_scheduler_address(address: str) -> None:
    """SettingError unless `address` is [PROTOCOL://]HOST:PORT with PORT in [1, 65535]."""
    match = _ADDRESS.match(address)
    if not match or not 1 <= int(match["port"]) <= 65535:
        raise SettingError(
            f"--scheduler {address!r}: allowed [tcp://]HOST:PORT with PORT in [1, 65535]"
        )


def chunks(study: Study) -> list[tuple[Cell, tuple[int, ...]]]:
    """Each cell's seeds in consecutive groups of `seeds_per_task`, in the study's order."""
    seeds = list(study.seed_list)
    step = study.seeds_per_task
    return [
        (cell, tuple(seeds[i : i + step]))
        for cell in study.cells()
        for i in range(0, len(seeds), step)
    ]


@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Client]:
    """A client of the cluster at `scheduler`, or of a new local cluster of `workers`
    single-threaded worker processes (closed on exit)."""
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnreachable(
                f"{scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT_S} s ({exc})"
            ) from exc
        with client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # A task's failure comes back through its future; what the workers log while
            # the cluster shuts down (heartbeats to a closed scheduler) is not the user's.
            silence_logs=logging.CRITICAL,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_study(
    study: Study, client: Client, progress: Callable[[int, int], None] | None = None
) -> list[RunRow]:
    """Every flight of `study` on `client`'s cluster; `progress(flights done, flights)` after
    each chunk. StudyRunError naming the task if one fails (the rest are cancelled)."""
    run_id = uuid.uuid4().hex[:8]
    plans = {name: client.scatter(plan, hash=False) for name, plan in study.plans.items()} | {
        name: client.submit(plan_mission, mission, key=f"plan-{name}-{run_id}", pure=False)
        for name, mission in study.missions.items()
    }
    controllers = {}
    for cell in study.cells():
        key = (cell.plan, cell.controller, cell.reference)
        if key not in controllers:
            controllers[key] = client.submit(
                build_controller,
                plans[cell.plan],
                cell.controller,
                cell.reference,
                study.sim,
                key=f"controller-{'-'.join(key)}-{run_id}",
                pure=False,
            )
    work = chunks(study)
    futures = []
    for i, (cell, seeds) in enumerate(work):
        futures.append(
            client.submit(
                fly_chunk,
                plans[cell.plan],
                controllers[(cell.plan, cell.controller, cell.reference)],
                cell,
                study.sim,
                seeds,
                key=f"fly-{i}-{run_id}",
                pure=False,
            )
        )
    index = {fut.key: i for i, fut in enumerate(futures)}
    results: list[list[RunRow] | None] = [None] * len(work)
    done, total = 0, study.runs
    try:
        for fut in as_completed(futures):
            i = index[fut.key]
            try:
                results[i] = fut.result()
            except Exception as exc:
                cell, seeds = work[i]
                raise StudyRunError(
                    f"flying {cell.plan} {cell.controller} {cell.reference} gust "
                    f"{cell.gust_sigma_mps:g} m/s hold {cell.gust_hold_s:g} s, seeds "
                    f"{seeds[0]}–{seeds[-1]}, failed: {type(exc).__name__}: {exc}"
                ) from exc
            done += len(results[i])
            if progress is not None:
                progress(done, total)
    except BaseException:
        client.cancel([*plans.values(), *controllers.values(), *futures])
        raise
    return [row for chunk in results for row in chunk]
