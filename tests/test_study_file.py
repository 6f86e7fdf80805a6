"""Study files: a good one is read as written; a bad one, or a bad flag of `groundstation
study`, exits 2 naming the file or flag, the field and the allowed range, before Dask starts,
with no traceback and nothing written. Property tests generate both kinds of file."""

import contextlib
import io
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.planning.mission import load_mission
from groundstation.planning.planfile import load_plan
from groundstation.sim.settings import (
    BATCH_FLIGHT_STEPS_MAX,
    CONTROL_HZ,
    GUST_HOLD_S,
    GUST_SIGMA_MPS,
    RATE_HZ,
    SEED_MAX,
    STUDY_SEEDS,
    TERMINAL_WEIGHT,
    flight_steps,
)
from groundstation.study.spec import LIST_MAX, RUNS_MAX, SEEDS_PER_TASK, load_study

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
PLANS = sorted(str(p) for p in (MISSIONS / "plans").glob("*.plan.json"))
MISSION_FILES = sorted(str(p) for p in MISSIONS.glob("*.toml") if p.name != "fleet.toml")
DURATIONS_S = {p: load_plan(p).duration_s for p in PLANS} | {
    m: load_mission(m).duration_s for m in MISSION_FILES
}
# hypothesis's default count: each example reads (or refuses) one file through the real
# loader, and 300 took three times as long for the same properties
PROPERTY = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # an ASCII JSON string is a TOML basic string
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def toml_text(doc: dict) -> str:
    top = [f"{k} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [
        f"\n[{k}]\n" + "".join(f"{kk} = {toml_value(vv)}\n" for kk, vv in v.items())
        for k, v in doc.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top) + "\n" + "".join(tables)


def unique_floats(lo, hi, min_size=1, max_size=4, exclude_min=False):
    return st.lists(
        st.floats(lo, hi, exclude_min=exclude_min),
        min_size=min_size,
        max_size=max_size,
        unique=True,
    )


@st.composite
def good_studies(draw) -> dict:
    """A study document every field of which is inside its range."""
    doc = {}
    plans = draw(st.lists(st.sampled_from(PLANS), max_size=3, unique=True))
    missions = draw(st.lists(st.sampled_from(MISSION_FILES), max_size=2, unique=True))
    stems = [Path(p).name.removesuffix(".plan.json") for p in plans]
    missions = [m for m in missions if Path(m).stem not in stems]
    if not plans and not missions:
        plans = [PLANS[0]]
    if plans:
        doc["plans"] = plans
    if missions:
        doc["missions"] = missions
    doc["controllers"] = draw(
        st.lists(st.sampled_from(["ldp", "baseline"]), min_size=1, unique=True)
    )
    if draw(st.booleans()):
        doc["references"] = draw(
            st.lists(st.sampled_from(["default", "optimal", "initial"]), min_size=1, unique=True)
        )
    doc["gust_sigma_mps"] = draw(unique_floats(GUST_SIGMA_MPS.lo, GUST_SIGMA_MPS.hi))
    if draw(st.booleans()):
        doc["gust_hold_s"] = draw(unique_floats(GUST_HOLD_S.lo, GUST_HOLD_S.hi, max_size=3))
    doc["seeds"] = draw(st.integers(1, 300))
    if draw(st.booleans()):
        doc["seed0"] = draw(st.integers(0, SEED_MAX - doc["seeds"] + 1))
    rate = draw(st.floats(RATE_HZ.lo, RATE_HZ.hi)) if draw(st.booleans()) else None
    longest_s = max(DURATIONS_S[f] for f in [*plans, *missions])
    fits = BATCH_FLIGHT_STEPS_MAX // flight_steps(longest_s, rate or 200.0)
    if draw(st.booleans()):
        doc["seeds_per_task"] = draw(st.integers(1, min(fits, int(SEEDS_PER_TASK.hi))))
    if rate is not None:
        sim = {"rate_hz": rate}
        if draw(st.booleans()):
            sim["control_hz"] = rate / draw(st.integers(1, 10))
        if draw(st.booleans()):
            sim["weights"] = draw(st.sampled_from(["paper", "bryson-rule"]))
        if draw(st.booleans()):
            sim["gains"] = draw(st.sampled_from(["bryson", "lqr"]))
        if draw(st.booleans()):
            sim["terminal_weight"] = draw(st.floats(TERMINAL_WEIGHT.lo, TERMINAL_WEIGHT.hi))
        doc["sim"] = sim
    return doc


NOT_NUMBERS = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.text(alphabet="abc12 ", max_size=4),
    st.booleans(),
    st.lists(st.integers(0, 3), max_size=2),
)


def outside_floats(lo, hi, lo_open=False):
    finite = dict(allow_nan=False, allow_infinity=False)
    return st.one_of(
        NOT_NUMBERS,
        st.floats(max_value=lo, exclude_max=not lo_open, **finite),
        st.floats(min_value=hi, exclude_min=True, **finite),
    )


def outside_ints(lo, hi):
    return st.one_of(
        NOT_NUMBERS,
        st.integers(max_value=lo - 1),
        st.integers(min_value=hi + 1),
        st.floats(lo, hi, allow_nan=False),  # 5.0 is not an integer count
    )


@st.composite
def broken_studies(draw, tmp_dir: Path) -> tuple[dict | bytes, str]:
    """A good study with one thing broken, and the field its error must name."""
    doc = draw(good_studies())
    kind = draw(
        st.sampled_from(
            [
                "number",
                "list-entry",
                "list-shape",
                "missing",
                "unknown",
                "plan-file",
                "seed-range",
                "control-rate",
                "too-many-runs",
                "sim-table",
                "too-much-memory",
                "not-toml",
            ]
        )
    )
    if kind == "number":
        key, strategy = draw(
            st.sampled_from(
                [
                    ("seeds", outside_ints(1, int(STUDY_SEEDS.hi))),
                    ("seed0", outside_ints(0, SEED_MAX)),
                    ("seeds_per_task", outside_ints(1, int(SEEDS_PER_TASK.hi))),
                    ("sim.rate_hz", outside_floats(RATE_HZ.lo, RATE_HZ.hi)),
                    ("sim.control_hz", outside_floats(0.0, CONTROL_HZ.hi, lo_open=True)),
                    ("sim.terminal_weight", outside_floats(TERMINAL_WEIGHT.lo, TERMINAL_WEIGHT.hi)),
                ]
            )
        )
        value = draw(strategy)
        if key.startswith("sim."):
            doc.setdefault("sim", {})[key[4:]] = value
        else:
            doc[key] = value
        return doc, key
    if kind == "list-entry":
        key, strategy = draw(
            st.sampled_from(
                [
                    ("gust_sigma_mps", outside_floats(GUST_SIGMA_MPS.lo, GUST_SIGMA_MPS.hi)),
                    ("gust_hold_s", outside_floats(GUST_HOLD_S.lo, GUST_HOLD_S.hi)),
                    ("controllers", st.sampled_from(["LDP", "pid", "", 3, 1.5])),
                    ("references", st.sampled_from(["optimum", "Default", 0])),
                ]
            )
        )
        values = list(doc.get(key, [0.0] if key == "gust_hold_s" else ["default"]))
        at = draw(st.integers(0, len(values)))
        values.insert(at, draw(strategy))
        doc[key] = values
        return doc, f"{key}[{at}]"
    if kind == "list-shape":
        key = draw(st.sampled_from(["gust_sigma_mps", "controllers", "plans", "references"]))
        shape = draw(st.sampled_from(["empty", "scalar", "repeated", "too-long"]))
        good = doc.get(key) or {"plans": [PLANS[0]], "references": ["default"]}[key]
        doc[key] = {
            "empty": [],
            "scalar": good[0],
            "repeated": [*good, good[0]],
            "too-long": [good[0]] * (LIST_MAX + 1),
        }[shape]
        return doc, key
    if kind == "missing":
        key = draw(st.sampled_from(["controllers", "gust_sigma_mps", "seeds", "plans"]))
        doc.pop(key, None)
        if key == "plans":
            doc.pop("missions", None)
        return doc, key
    if kind == "unknown":
        if draw(st.booleans()):
            doc[draw(st.sampled_from(["seed", "gusts", "plan", "Seeds"]))] = 1
            return doc, "unknown field"
        doc.setdefault("sim", {})[draw(st.sampled_from(["rate", "dt", "kappa"]))] = 1
        return doc, "sim."
    if kind == "plan-file":
        what = draw(st.sampled_from(["absent", "directory", "not-a-plan", "same-name"]))
        elsewhere = tmp_dir / "elsewhere" / Path(PLANS[0]).name  # another file, the same name
        elsewhere.parent.mkdir(exist_ok=True)
        elsewhere.write_bytes(Path(PLANS[0]).read_bytes())
        bad = {
            "absent": str(tmp_dir / "no-such.plan.json"),
            "directory": str(tmp_dir),
            "not-a-plan": str(MISSIONS / "README.md"),
            "same-name": str(elsewhere),
        }[what]
        plans = doc.get("plans", [])
        if what == "same-name" and PLANS[0] not in plans:
            plans = [PLANS[0], *plans]
        doc["plans"] = [*plans, bad]
        return doc, f"plans[{len(plans)}]"
    if kind == "seed-range":
        doc["seeds"] = draw(st.integers(2, 300))
        doc["seed0"] = draw(st.integers(SEED_MAX - doc["seeds"] + 2, SEED_MAX))
        return doc, "seed0"
    if kind == "control-rate":
        doc["sim"] = {"rate_hz": 200.0, "control_hz": draw(st.sampled_from([70.0, 30.0, 150.0]))}
        return doc, "sim.control_hz"
    if kind == "too-many-runs":
        doc["seeds"] = int(STUDY_SEEDS.hi)
        doc["gust_sigma_mps"] = [0.5 * i for i in range(LIST_MAX)]  # 32 × 10⁴ flights
        return doc, "seeds"
    if kind == "too-much-memory":  # 21001 steps a flight of the 10.5 s hardware plan
        doc["plans"], doc["sim"] = [str(MISSIONS / "plans" / "hardware.plan.json")], {}
        doc.pop("missions", None)
        doc["sim"]["rate_hz"] = 2000.0
        doc["seeds_per_task"] = draw(st.integers(BATCH_FLIGHT_STEPS_MAX // 21001 + 1, 1000))
        return doc, "seeds_per_task"
    if kind == "sim-table":
        doc["sim"] = draw(st.sampled_from([1, "fast", [200.0]]))
        return doc, "sim"
    return draw(
        st.sampled_from(
            [
                (b"plans = [", "not valid TOML"),
                (b"\xff\xfe\x00garbage", "not UTF-8 text"),
                (b"seeds = 5\nseeds = 6\n", "not valid TOML"),
                (b"[[x]", "not valid TOML"),
            ]
        )
    )


def run_study_cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(["study", *argv])
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def write_study(tmp_path: Path, doc: dict | bytes) -> Path:
    path = tmp_path / "study.toml"
    path.write_bytes(doc if isinstance(doc, bytes) else toml_text(doc).encode())
    return path


@pytest.mark.wall_s(18)
@PROPERTY
@given(doc=good_studies())
def test_a_good_study_file_is_read_as_written(doc, tmp_path):
    study = load_study(write_study(tmp_path, doc))
    names = [Path(p).name.removesuffix(".plan.json") for p in doc.get("plans", [])]
    assert list(study.plans) == names
    assert list(study.missions) == [Path(m).stem for m in doc.get("missions", [])]
    assert study.controllers == tuple(doc["controllers"])
    assert study.gust_sigmas_mps == tuple(doc["gust_sigma_mps"])
    assert study.gust_holds_s == tuple(doc.get("gust_hold_s", [0.0]))
    assert (study.seeds, study.seed0) == (doc["seeds"], doc.get("seed0", 0))
    assert study.seeds_per_task == doc.get("seeds_per_task", 25)
    sim = doc.get("sim", {})
    assert study.sim.rate_hz == sim.get("rate_hz", 200.0)
    assert study.sim.control_hz == sim.get("control_hz")
    assert study.sim.terminal_weight == sim.get("terminal_weight", 3.0)
    refs = doc.get("references", ["default"])
    resolved = {
        (c, r if r != "default" else {"ldp": "optimal", "baseline": "initial"}[c])
        for c in doc["controllers"]
        for r in refs
    }
    per_plan = len(resolved) * len(study.gust_sigmas_mps) * len(study.gust_holds_s)
    assert len(study.cells()) == (len(names) + len(study.missions)) * per_plan
    assert study.runs == len(study.cells()) * study.seeds <= RUNS_MAX


@pytest.mark.wall_s(7)
@PROPERTY
@given(data=st.data())
def test_a_broken_study_file_exits_2_naming_file_and_field(data, tmp_path):
    doc, field = data.draw(broken_studies(tmp_path))
    path = write_study(tmp_path, doc)
    out = tmp_path / "out"
    code, err = run_study_cli([str(path), "--out", str(out)])
    assert code == 2, err
    assert err.startswith(f"error: {path}: ") and err.count("\n") == 1, err
    assert field in err, err
    assert "Traceback" not in err
    assert not out.exists()


@pytest.fixture
def good_file(tmp_path):
    return write_study(
        tmp_path,
        {"plans": [PLANS[0]], "controllers": ["ldp"], "gust_sigma_mps": [1.0], "seeds": 1},
    )


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
        (["--scheduler", "not an address"], "--scheduler"),
        (["--scheduler", "127.0.0.1:8786", "--workers", "2"], "--workers"),
        (["--workers", "0"], "argument --workers"),
        (["--workers", "nan"], "argument --workers"),
    ],
)
def test_bad_study_flags_exit_2_naming_the_flag(good_file, tmp_path, argv, named):
    out = tmp_path / "out"
    code, err = run_study_cli([str(good_file), *argv, "--out", str(out)])
    assert code == 2 and named in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_flight_too_long_to_hold_in_memory_is_refused(tmp_path):
    long = tmp_path / "long.toml"  # three 600 s segments: 3.6 million steps at 2000 Hz
    long.write_text(
        'name = "long"\nstart = "A"\n[waypoints]\nA = [0.0, 0.0, 0.0]\nB = [1.0, 0.0, 0.0]\n'
        + "".join(f'[[segments]]\nto = "{w}"\nduration_s = 600.0\n' for w in "BAB")
    )
    study = write_study(
        tmp_path,
        {
            "missions": [str(long)],
            "controllers": ["ldp"],
            "gust_sigma_mps": [1.0],
            "seeds": 1,
            "seeds_per_task": 1,
            "sim": {"rate_hz": 2000.0},
        },
    )
    code, err = run_study_cli([str(study), "--out", str(tmp_path / "out")])
    assert code == 2 and "field sim.rate_hz: long: sim.rate_hz 2000 Hz over 1800 s" in err, err
    assert f"allowed at most {BATCH_FLIGHT_STEPS_MAX}" in err


def test_out_onto_a_file_and_a_directory_as_study_are_refused(good_file, tmp_path):
    a_file = tmp_path / "runs.csv"
    a_file.write_text("keep me")
    code, err = run_study_cli([str(good_file), "--out", str(a_file)])
    assert code == 2 and "--out" in err and "is a file" in err
    assert a_file.read_text() == "keep me"
    code, err = run_study_cli([str(tmp_path), "--out", str(tmp_path / "out")])
    assert code == 2 and "is a directory, not a study file" in err
    code, err = run_study_cli([str(tmp_path / "absent.toml")])
    assert code == 2 and "no such study file" in err
