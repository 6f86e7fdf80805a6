"""Plans are verified on every load: the content hash, and the re-check from the model.

Edits of a shipped plan are refused by `load_plan`, `sim`, `fly` (headless and with the UI),
`plan --warm` and the TUI's picker, naming the node, the quantity and its limit; nothing is
armed or written. A forger who recomputes the hash is still stopped by the re-check.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.fly.plans import list_plans
from groundstation.planning.planfile import CONTENT_HASH_KEY, PlanError, content_hash, load_plan

ROOT = Path(__file__).resolve().parents[1]
PLANS = ROOT / "missions" / "plans"
HARDWARE = PLANS / "hardware.plan.json"


def edited(tmp_path: Path, edit: Callable[[dict], None], *, rehash: bool = False) -> Path:
    doc = json.loads(HARDWARE.read_text())
    edit(doc)
    if rehash:
        doc[CONTENT_HASH_KEY] = content_hash(doc)
    path = tmp_path / "edited.plan.json"
    path.write_text(json.dumps(doc))
    return path


def set_tension(doc: dict) -> None:
    doc["trajectory"]["u"][40][2] = 50.0  # cable 2 at node 40


def move_final(doc: dict) -> None:
    doc["trajectory"]["x"][-1][0] += 10.0


@pytest.mark.parametrize("path", sorted(PLANS.glob("*.plan.json")), ids=lambda p: p.name)
def test_shipped_plans_pass_their_recheck(path):
    plan = load_plan(path)
    assert plan.trajectory.x.shape[0] == plan.solver["nodes"]


@pytest.mark.parametrize("rehash", [False, True], ids=["as-edited", "hash-recomputed"])
@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (set_tension, ["node 40 ", "tension of cable 2 = 50 N", "allowed [0, 4.5] N"]),
        (move_final, ["node 65 ", "north_m = 10 m", "waypoint A at rest has 0 m"]),
        (
            lambda d: d["trajectory"]["u"][10].__setitem__(1, 1.5),
            ["node 10 ", "sector angle of cable 1", "allowed [-50.2, -20.2]°"],
        ),
        (
            lambda d: d["trajectory"]["x"][20].__setitem__(4, 0.3),
            ["node 20 ", "pitch = 17.19°", "allowed ±10°"],
        ),
        (
            lambda d: d["trajectory"]["xdot"][7].__setitem__(8, 3.0),
            ["node 7 ", "stored rate of v_down_mps = 3", "the model gives"],
        ),
        (
            lambda d: d["trajectory"]["x"][30].__setitem__(1, d["trajectory"]["x"][30][1] + 0.05),
            ["midpoint of nodes", "dynamics defect of east_m", "allowed ≤ 1e-05"],
        ),
        (
            lambda d: d["segments"][1].__setitem__("t_start_s", 4.0),
            ["segments[1] (B -> B)", "t_start_s = 4 s", "must equal the previous end, 5 s"],
        ),
        (
            lambda d: d["waypoints_ned_m"].__setitem__("B", [1.5, 1.8, -1.9]),
            ["node 30 ", "down_m = -0.9 m", "waypoint B at rest has -1.9 m"],
        ),
        (
            lambda d: d["initial_guess"]["u"][5].__setitem__(6, -1.0),
            ["initial_guess node 5 ", "tension of cable 4 = -1 N"],
        ),
        (
            lambda d: d["trajectory"]["t_s"].__setitem__(3, d["trajectory"]["t_s"][2]),
            ["field trajectory", "node 3 ", "is not after node 2"],
        ),
    ],
    ids=[
        "tension",
        "final-state",
        "sector",
        "tilt",
        "node-rate",
        "midpoint",
        "segment-time",
        "waypoint",
        "initial-guess",
        "times",
    ],
)
def test_edited_plan_is_refused_naming_node_quantity_and_limit(tmp_path, edit, expected, rehash):
    path = edited(tmp_path, edit, rehash=rehash)
    with pytest.raises(PlanError) as err:
        load_plan(path)
    message = str(err.value)
    assert message.startswith(str(path))
    for part in expected:
        assert part in message


def test_an_edit_the_recheck_cannot_see_is_refused_by_the_content_hash(tmp_path):
    path = edited(tmp_path, lambda d: d["summary"].__setitem__("max_tilt_deg", 0.1))
    with pytest.raises(PlanError, match=f"field {CONTENT_HASH_KEY} does not match"):
        load_plan(path)
    with pytest.raises(PlanError, match="re-plan mission 'hardware'"):
        load_plan(path)


def test_an_older_plan_format_says_how_to_replan(tmp_path):
    def to_v1(doc: dict) -> None:
        doc["version"] = 1
        del doc[CONTENT_HASH_KEY]

    path = edited(tmp_path, to_v1)
    with pytest.raises(PlanError) as err:
        load_plan(path)
    assert "version: 1 is an older plan format" in str(err.value)
    assert f"groundstation plan MISSION.toml -o {path}" in str(err.value)


def _refusal(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "node 40 " in err and "tension of cable 2 = 50 N" in err, err
    return err


def test_sim_refuses_an_edited_plan(tmp_path, capsys):
    path = edited(tmp_path, set_tension)
    _refusal(capsys, ["sim", str(path), "--seeds", "1", "--out", str(tmp_path / "plots")])
    assert not (tmp_path / "plots").exists()


def test_fly_headless_refuses_an_edited_plan_before_anything_arms(tmp_path, capsys):
    path = edited(tmp_path, set_tension)
    logs = tmp_path / "logs"
    err = _refusal(
        capsys, ["fly", "--headless", "--mock", "--plan", str(path), "--log-dir", str(logs)]
    )
    assert "nothing armed" in err
    assert not logs.exists()  # no mock started, no log written


def test_fly_with_the_ui_refuses_an_edited_plan_before_the_ui_starts(tmp_path, capsys):
    path = edited(tmp_path, set_tension)
    _refusal(
        capsys,
        ["fly", "--mock", "--no-gamepad", "--plan", str(path), "--log-dir", str(tmp_path / "logs")],
    )
    assert not (tmp_path / "logs").exists()


def test_warm_start_refuses_an_edited_plan(tmp_path, capsys):
    path = edited(tmp_path, set_tension)
    out = tmp_path / "new.plan.json"
    _refusal(
        capsys,
        ["plan", str(ROOT / "missions" / "hardware.toml"), "-o", str(out), "--warm", str(path)],
    )
    assert not out.exists()


def test_the_picker_lists_an_edited_plan_as_refused(tmp_path):
    for p in PLANS.glob("*.plan.json"):
        shutil.copy(p, tmp_path / p.name)
    edited(tmp_path, set_tension).rename(tmp_path / "tampered.plan.json")
    choices = {c.path.name: c for c in list_plans(tmp_path)}
    bad = choices["tampered.plan.json"]
    assert bad.refused and bad.describe().startswith("REFUSED: ")
    assert "node 40 " in bad.describe() and "tension of cable 2 = 50 N" in bad.describe()
    assert all(not c.refused for name, c in choices.items() if name != "tampered.plan.json")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    key=st.sampled_from(["x", "xdot", "u"]),
    node=st.integers(0, 65),
    column=st.integers(0, 7),
    delta=st.floats(1e-3, 1e3) | st.floats(-1e3, -1e-3),
)
def test_any_changed_number_is_refused_even_with_a_recomputed_hash(key, node, column, delta):
    """Every change of a trajectory value by 1e-3 or more is a re-check failure (the forger's
    recomputed hash does not help) or, at most, caught by the hash."""
    doc = json.loads(HARDWARE.read_text())
    doc["trajectory"][key][node][column] += delta
    doc[CONTENT_HASH_KEY] = content_hash(doc)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "forged.plan.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(PlanError) as err:
            load_plan(path)
    assert f"node {node} " in str(err.value) or "midpoint of nodes" in str(err.value)
