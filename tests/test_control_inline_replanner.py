"""The inline re-planner on a virtual clock: the worker process's answer, at the first poll
after the request, timed in simulated time; late, forgotten and failed requests as the
worker has them."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from groundstation.control.inline_replanner import WALL_LIMIT_S, InlineReplanner
from groundstation.control.replanner import GainSettings, Replanner
from groundstation.planning.mission import load_mission
from groundstation.planning.planfile import load_plan
from groundstation.planning.state import PayloadState
from groundstation.simtime.loop import VirtualClock, VirtualTimeLoop

pytestmark = pytest.mark.xdist_group("replanner")

TICK_S = 0.02


@pytest.fixture(scope="module")
def hardware(missions_dir):
    return load_mission(missions_dir / "hardware.toml"), load_plan(
        missions_dir / "plans" / "hardware.plan.json"
    )


def state_at(plan, t_s: float, push: float = 0.01) -> PayloadState:
    return PayloadState.from_arrays(plan.trajectory.state(t_s) + push, plan.trajectory.input(t_s))


def _on_virtual_clock(body):
    """Run `body(clock)` on a virtual-time loop; its result."""

    async def main():
        return await body(VirtualClock(asyncio.get_running_loop()))

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(main())


@pytest.fixture(scope="module")
def inline_flight(hardware):
    """One inline re-planner through a sequence of requests, each polled every tick."""
    mission, plan = hardware
    state = state_at(plan, 1.5)

    async def body(clock):
        seen = {}
        with InlineReplanner(mission, clock=clock) as replanner:
            seen["ready_at_start"] = replanner.check_ready()
            await clock.sleep(TICK_S)
            seen["ready_s"] = clock.now_s() if replanner.check_ready() else None
            replanner.request(state, "B", duration_s=3.5, deadline_s=5.0)
            seen["asked_s"] = clock.now_s()
            seen["same_time"] = replanner.poll()
            await clock.sleep(TICK_S)
            seen["answer"], seen["answer_s"] = replanner.poll(), clock.now_s()
            traj = seen["answer"].plan.trajectory
            later = PayloadState.from_arrays(traj.state(0.1) + 0.003, traj.input(0.1))
            replanner.request(later, "B", duration_s=3.4, warm_from_s=0.1, deadline_s=5.0)
            await clock.sleep(TICK_S)
            seen["warm"] = replanner.poll()
            replanner.request(state_at(plan, 2.0), "A", duration_s=4.0, deadline_s=0.01)
            await clock.sleep(2 * TICK_S)  # the first poll after the deadline
            seen["late"] = replanner.poll()
            replanner.request(state, "B", duration_s=3.5, deadline_s=5.0)
            replanner.forget()
            seen["forgotten"] = (replanner.busy, replanner.poll())
            seen["next_id"] = replanner.request(state_at(plan, 2.5, 0.05), "B", duration_s=0.2)
            await clock.sleep(TICK_S)
            seen["failed"] = replanner.poll()
            seen["wall"] = list(replanner.wall_summaries)
        return seen

    return state, _on_virtual_clock(body)


def test_ready_and_answered_at_the_first_poll_after_asking(inline_flight):
    _, seen = inline_flight
    assert seen["ready_at_start"] is False  # built on the thread
    assert seen["ready_s"] == pytest.approx(TICK_S)
    assert seen["same_time"] is None  # never at the time it was asked: whatever the thread
    answer = seen["answer"]
    assert answer.ok and not answer.late and answer.request_id == 1
    assert answer.latency_s == pytest.approx(seen["answer_s"] - seen["asked_s"]) == TICK_S


def test_the_summary_is_timed_on_the_flight_clock_and_the_wall_times_kept_aside(inline_flight):
    _, seen = inline_flight
    s, wall = seen["answer"].summary, seen["wall"][0]
    assert (s.solve_time_s, s.gains_time_s, s.worker_time_s) == (0.0, 0.0, 0.0)
    assert 0 < wall.solve_time_s < wall.worker_time_s  # IPOPT did run, in wall time
    assert (s.to, s.iterations, s.cost_n2, s.warm) == (
        wall.to,
        wall.iterations,
        wall.cost_n2,
        wall.warm,
    )
    warm = seen["warm"]
    assert warm.ok and warm.summary.warm


def test_late_forgotten_and_failed_requests(inline_flight):
    _, seen = inline_flight
    late = seen["late"]
    assert late.late and not late.ok and late.plan is None
    assert "late: no plan within the deadline of 0.01 s" in late.reason
    assert late.latency_s == pytest.approx(2 * TICK_S)
    assert seen["forgotten"] == (False, None)
    failed = seen["failed"]
    assert failed.request_id == seen["next_id"] == 5 and not failed.ok and not failed.late
    assert "no feasible plan" in failed.reason


def test_the_answer_is_the_worker_processes_own(inline_flight, hardware):
    """The same solver code: the worker process plans the same state to the same plan."""
    state, seen = inline_flight
    inline = seen["answer"]
    # IPOPT's wall-time guard as the inline one's (WALL_LIMIT_S): at the worker's default
    # 1 s, beside two busy loops the niced worker's solve stopped at it ("no feasible plan")
    with Replanner(hardware[0], solve_limit_s=WALL_LIMIT_S) as worker:
        worker.wait_ready()
        worker.request(state, "B", duration_s=3.5, deadline_s=60.0)
        answer = worker.wait()
    assert answer.ok
    a, b = inline.plan.trajectory, answer.plan.trajectory
    assert np.allclose(a.x, b.x, rtol=0, atol=1e-9) and np.allclose(a.u, b.u, rtol=0, atol=1e-9)
    assert inline.summary.iterations == answer.summary.iterations
    assert inline.summary.cost_n2 == pytest.approx(answer.summary.cost_n2, rel=1e-6, abs=1e-15)
    assert np.allclose(inline.table.rows, answer.table.rows, rtol=0, atol=1e-9)
    assert np.array_equal(inline.table.t_s, answer.table.t_s)


def test_a_worker_that_cannot_be_built_is_refused_with_its_reason(hardware):
    async def body(clock):
        replanner = InlineReplanner(hardware[0], GainSettings(weights="none such"), clock=clock)
        await clock.sleep(TICK_S)
        try:
            with pytest.raises(RuntimeError, match="re-planner failed to start: "):
                replanner.check_ready()
            replanner.request(state_at(hardware[1], 1.0), "B", deadline_s=1.0)
            await clock.sleep(TICK_S)
            return replanner.poll()
        finally:
            replanner.close()

    failed = _on_virtual_clock(body)
    assert not failed.ok and failed.reason == "re-planner failed to start"
