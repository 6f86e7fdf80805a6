"""The re-planner worker process: plans with gains and a summary, warm re-plans, deadlines,
failures with their reason, a dead worker."""

import numpy as np
import pytest

from groundstation.control.command import InputLimits
from groundstation.control.feedback import NeighbouringFeedback
from groundstation.control.replanner import Replanner
from groundstation.planning.mission import load_mission
from groundstation.planning.planfile import load_plan
from groundstation.planning.state import PayloadState

pytestmark = pytest.mark.xdist_group("replanner")


@pytest.fixture(scope="module")
def hardware(missions_dir):
    return load_mission(missions_dir / "hardware.toml"), load_plan(
        missions_dir / "plans" / "hardware.plan.json"
    )


@pytest.fixture(scope="module")
def replanner(hardware):
    # IPOPT's own wall-time limit well above a solve's: beside two busy loops the niced
    # worker's 0.15 s solve took past the default 1 s, and a feasible re-plan came back
    # "no feasible plan" (IPOPT gives up at its limit). An infeasible one is still told as
    # such: IPOPT says so on its own, after 1.5–6 s here.
    with Replanner(hardware[0], solve_limit_s=30.0) as worker:
        worker.wait_ready()
        yield worker


def state_at(plan, t_s: float, push: float = 0.01) -> PayloadState:
    return PayloadState.from_arrays(plan.trajectory.state(t_s) + push, plan.trajectory.input(t_s))


def test_a_replan_brings_plan_gains_and_summary(replanner, hardware):
    mission, plan = hardware
    state = state_at(plan, 1.5)
    replanner.request(state, "B", duration_s=3.5, deadline_s=60.0)
    answer = replanner.wait()
    assert answer.ok and not answer.late and answer.reason == ""
    traj = answer.plan.trajectory
    assert np.array_equal(traj.x[0], state.x_array) and np.array_equal(traj.u[0], state.u_array)
    assert answer.plan.duration_s == pytest.approx(3.5)
    s = answer.summary
    assert s.to == "B" and not s.warm and s.duration_s == pytest.approx(3.5)
    assert s.tension_min_n == pytest.approx(traj.u[:, 0::2].min())
    assert s.tension_max_n == pytest.approx(traj.u[:, 0::2].max())
    assert s.cost_n2 <= 1e-8 and 0 <= s.max_tilt_deg <= mission.attitude_limit_deg + 0.5
    assert 0 < s.solve_time_s < s.worker_time_s <= answer.latency_s
    # the table flies: at t = 0 the reference is the measured state, so no feedback acts
    ctrl = NeighbouringFeedback(answer.table, InputLimits.for_params(mission.params, 0.0))
    cmd = ctrl.command(0.0, state.x_array)
    assert np.allclose(cmd.x_ref, state.x_array, atol=1e-12)
    assert np.allclose(cmd.u, state.u_array, atol=1e-12)
    assert ctrl.t_end_s == pytest.approx(3.5)
    # the next re-plan along this one starts warm from it
    later = PayloadState.from_arrays(traj.state(0.1) + 0.003, traj.input(0.1))
    replanner.request(later, "B", duration_s=3.4, warm_from_s=0.1, deadline_s=60.0)
    again = replanner.wait()
    assert again.ok and again.summary.warm
    assert np.array_equal(again.plan.trajectory.x[0], later.x_array)


def test_late_and_failed_replans_say_why(replanner, hardware):
    _, plan = hardware
    first = replanner.request(state_at(plan, 2.0), "A", duration_s=4.0, deadline_s=1e-4)
    late = replanner.wait()
    assert late.request_id == first and late.late and not late.ok
    assert "late: no plan within the deadline" in late.reason and late.plan is None
    with pytest.raises(RuntimeError, match="no re-plan is pending"):
        replanner.wait()
    # the late answer is dropped; the next request gets its own answer
    moving = state_at(plan, 2.5, push=0.05)
    second = replanner.request(moving, "B", duration_s=0.2, deadline_s=60.0)
    with pytest.raises(RuntimeError, match="still pending"):
        replanner.request(moving, "B")
    failed = replanner.wait()
    assert failed.request_id == second and not failed.ok and not failed.late
    assert "no feasible plan" in failed.reason
    with pytest.raises(ValueError, match="deadline_s"):
        replanner.request(moving, "B", deadline_s=0.0)
    replanner.request(moving, "Z", deadline_s=60.0)
    unknown = replanner.wait()
    assert not unknown.ok and "waypoint 'Z' is not in the mission" in unknown.reason


def test_a_dead_worker_is_a_failure_not_a_hang(hardware):
    mission, plan = hardware
    worker = Replanner(mission)
    try:
        worker._process.kill()
        worker._process.join(10)
        worker.request(state_at(plan, 1.0), "B", deadline_s=60.0)
        answer = worker.wait()
        assert not answer.ok and not answer.late
        assert "re-planner worker exited" in answer.reason
    finally:
        worker.close()
    assert not worker._process.is_alive()
