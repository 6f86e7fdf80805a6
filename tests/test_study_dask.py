"""`groundstation study` on Dask: the same study file gives the same table whether it runs on
the local cluster, on a two-worker cluster given by --scheduler, or with no Dask at all; a
failing task is an error with nothing written; an absent scheduler is refused."""

import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from distributed import LocalCluster

from groundstation.cli import main
from groundstation.control.factory import reference_of
from groundstation.model import model_for
from groundstation.sim.closed_loop import simulate
from groundstation.sim.metrics import run_metrics
from groundstation.study import schedule
from groundstation.study.results import table_csv
from groundstation.study.spec import load_study
from groundstation.study.tasks import build_controller, fly_chunk, sim_config

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

STUDY = """
plans = ["{plans}/paper-tf2.3.plan.json"]
missions = ["short.toml"]
controllers = ["ldp", "baseline"]
gust_sigma_mps = [0.0, 3.0]
gust_hold_s = [0.25]
seeds = 3
seed0 = 7
seeds_per_task = 2

[sim]
control_hz = 50.0
"""


@pytest.fixture(scope="module")
def study_file(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("study")
    (d / "short.toml").write_text((MISSIONS / "paper-tf2.3.toml").read_text())
    path = d / "small.toml"
    path.write_text(STUDY.format(plans=MISSIONS / "plans"))
    return path


def without_dask(study_file: Path) -> str:
    """The table computed by calling the tasks in this process, one after another."""
    from groundstation.study.tasks import plan_mission

    study = load_study(study_file)
    plans = dict(study.plans) | {n: plan_mission(m) for n, m in study.missions.items()}
    controllers, rows = {}, []
    for cell, seeds in schedule.chunks(study):
        key = (cell.plan, cell.controller, cell.reference)
        if key not in controllers:
            controllers[key] = build_controller(plans[cell.plan], *key[1:], study.sim)
        rows += fly_chunk(plans[cell.plan], controllers[key], cell, study.sim, seeds)
    return table_csv(rows)


@pytest.mark.wall_s(40)
@pytest.mark.timeout(900)  # 72 flights, a mission planned twice, two clusters started
def test_the_same_study_gives_the_same_table_locally_on_a_cluster_and_without_dask(
    study_file, tmp_path, capsys
):
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert main(["study", str(study_file), "--workers", "1", "--out", str(local)]) == 0
    # Two workers of two threads each: tasks on one worker share its controller objects.
    with LocalCluster(
        n_workers=2, threads_per_worker=2, processes=True, dashboard_address=None
    ) as cluster:
        code = main(
            [
                "study",
                str(study_file),
                "--scheduler",
                cluster.scheduler_address,
                "--out",
                str(remote),
            ]
        )
        assert code == 0
        assert len(cluster.scheduler.workers) == 2
    out, err = capsys.readouterr()
    assert "8 combinations × 3 seeds = 24 flights in 16 tasks" in out
    assert "[##############################] 24/24 flights" in err
    table = (local / "runs.csv").read_text()
    assert table == (remote / "runs.csv").read_text()
    assert table == without_dask(study_file)
    assert (local / "summary.md").read_text() == (remote / "summary.md").read_text()
    for name in ("tracked_cost_vs_gust.png", "max_tension_error_vs_gust.png"):
        png = (local / name).read_bytes()
        assert png.startswith(b"\x89PNG") and struct.unpack(">II", png[16:24])[0] >= 640

    lines = table.splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]
    assert len(rows) == 24
    assert [r["seed"] for r in rows[:3]] == ["7", "8", "9"]
    assert {r["plan"] for r in rows} == {"paper-tf2.3", "short"}
    assert {(r["controller"], r["reference"]) for r in rows} == {
        ("ldp", "optimal"),
        ("baseline", "initial"),
    }
    assert all(r["diverged"] == "False" for r in rows)
    summary = (local / "summary.md").read_text()
    assert summary.count("\n| paper-tf2.3 |") == 4 and summary.count("\n| short |") == 4

    # A row is the one-seed simulation of that seed, to round-off.
    study = load_study(study_file)
    plan = study.plans["paper-tf2.3"]
    for r in (rows[4], rows[10]):  # ldp at 3 m/s, baseline at 3 m/s
        cell = next(
            c
            for c in study.cells()
            if (c.plan, c.controller, repr(c.gust_sigma_mps))
            == (r["plan"], r["controller"], r["gust_sigma_mps"])
        )
        assert cell.gust_sigma_mps == 3.0
        ctrl = build_controller(plan, cell.controller, cell.reference, study.sim)
        one = run_metrics(
            simulate(
                model_for(plan.params),
                ctrl,
                reference_of(plan, cell.reference),
                sim_config(study.sim, cell),
                np.random.default_rng(int(r["seed"])),
            )
        )
        for key in ("tracked_cost_n2", "max_tension_error_n", "max_position_error_m"):
            assert float(r[key]) == pytest.approx(getattr(one, key), rel=1e-9)


def test_a_failing_task_is_an_error_naming_it_and_nothing_is_written(
    study_file, tmp_path, monkeypatch, capsys
):
    def fly_or_fail(plan, controller, cell, sim, seeds):
        if cell.controller == "baseline" and 8 in seeds:
            raise FloatingPointError("injected")
        return fly_chunk(plan, controller, cell, sim, seeds)

    monkeypatch.setattr(schedule, "fly_chunk", fly_or_fail)
    out = tmp_path / "out"
    # Workers in this process, so they fly the patched function.
    with LocalCluster(
        n_workers=1, processes=False, protocol="tcp", dashboard_address=None
    ) as cluster:
        code = main(
            ["study", str(study_file), "--scheduler", cluster.scheduler_address, "--out", str(out)]
        )
    err = capsys.readouterr().err
    assert code == 1
    assert "baseline initial gust" in err and "seeds 7–8" in err and "injected" in err
    assert "no results written" in err and not out.exists()


def test_a_scheduler_that_does_not_answer_is_refused(study_file, tmp_path, capsys, monkeypatch):
    # Dask retries a refused connection until the timeout: 1 s here, not the command's 10
    monkeypatch.setattr(schedule, "CONNECT_TIMEOUT_S", 1)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    out = tmp_path / "out"
    code = main(
        ["study", str(study_file), "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2 and f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered" in err
    assert not out.exists()
