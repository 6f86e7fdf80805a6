"""`groundstation sim` refuses every flag outside its stated range before it flies or writes.

The contract for a bad value: exit 2, a message naming the flag, the value and the allowed
range, no traceback, nothing written. Property tests generate good and bad values.
"""

import argparse
import contextlib
import io
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.sim import cli as sim_cli
from groundstation.sim.settings import (
    CONTROL_HZ,
    GUST_HOLD_S,
    GUST_SIGMA_MPS,
    RATE_HZ,
    SEED0,
    SEED_MAX,
    SIM_SEEDS,
    TERMINAL_WEIGHT,
    Bound,
)

FLAGS: dict[str, Bound] = {
    "--seeds": SIM_SEEDS,
    "--seed0": SEED0,
    "--gust": GUST_SIGMA_MPS,
    "--gust-hold": GUST_HOLD_S,
    "--rate-hz": RATE_HZ,
    "--control-hz": CONTROL_HZ,
    "--terminal-weight": TERMINAL_WEIGHT,
}
PROPERTY = settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def run_sim(argv: list[str]) -> tuple[int, str]:
    """Exit code and stderr of `groundstation sim …` in this process."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(["sim", *argv])
        except SystemExit as exc:  # argparse refuses a flag's value this way
            code = exc.code
    return code, err.getvalue()


def assert_refused(argv: list[str], out, *names: str) -> str:
    code, err = run_sim([*argv, "--out", str(out)])
    assert code == 2, err
    assert "Traceback" not in err
    for name in names:
        assert name in err, err
    assert not out.exists()
    return err


def outside(bound: Bound) -> st.SearchStrategy[str]:
    """Flag texts a bound must refuse: non-numbers, non-finite, out of range, wrong kind."""
    lo, hi = bound.lo, bound.hi
    finite = dict(allow_nan=False, allow_infinity=False)
    numbers = st.one_of(
        st.floats(max_value=lo, exclude_max=not bound.lo_open, **finite),
        st.floats(min_value=hi, exclude_min=True, **finite),
    )
    texts = [
        st.sampled_from(["nan", "NaN", "inf", "-inf", "+inf", "1e999", "", "x", "2,5", "0x10"]),
        st.text(alphabet="abcxyz,;_ ", min_size=1, max_size=6),
    ]
    if bound.integer:
        ints = st.one_of(
            st.integers(max_value=int(lo) - 1), st.integers(min_value=int(hi) + 1)
        ).map(str)
        fractions = st.integers(int(lo), int(hi) - 1).map(lambda i: f"{i}.5")
        return st.one_of(ints, fractions, *texts)
    return st.one_of(numbers.map(repr), *texts)


def inside(bound: Bound) -> st.SearchStrategy[str]:
    if bound.integer:
        return st.integers(int(bound.lo), int(bound.hi)).map(str)
    values = st.floats(bound.lo, bound.hi, exclude_min=bound.lo_open)
    return values.map(repr)


@pytest.fixture(scope="module")
def plan_path(missions_dir):
    return str(missions_dir / "plans" / "paper-tf2.8.plan.json")


@pytest.fixture(scope="module")
def parser():
    p = argparse.ArgumentParser(prog="groundstation sim")
    sim_cli.add_arguments(p)
    return p


@PROPERTY
@given(data=st.data())
def test_any_flag_outside_its_range_is_refused_naming_it(data, plan_path, tmp_path):
    flag = data.draw(st.sampled_from(sorted(FLAGS)))
    text = data.draw(outside(FLAGS[flag]))
    assert_refused([plan_path, f"{flag}={text}"], tmp_path / "out", f"argument {flag}", "allowed")


@PROPERTY
@given(data=st.data())
def test_any_flag_inside_its_range_is_taken_as_given(data, parser, plan_path):
    flag = data.draw(st.sampled_from(sorted(FLAGS)))
    text = data.draw(inside(FLAGS[flag]))
    args = parser.parse_args([plan_path, f"{flag}={text}"])
    value = getattr(args, flag.removeprefix("--").replace("-", "_"))
    assert value == (int(text) if FLAGS[flag].integer else float(text))
    assert math.isfinite(value)


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--gust", "nan"),  # once flew with no gust at all
        ("--gust", "inf"),  # once printed NaN figures with exit 0
        ("--gust", "20.5"),
        ("--gust-hold", "nan"),
        ("--gust-hold", "-1"),
        ("--rate-hz", "nan"),
        ("--rate-hz", "5000"),
        ("--control-hz", "0"),
        ("--terminal-weight", "nan"),
        ("--terminal-weight", "0.5"),
        ("--seed0", "-5"),
        ("--seeds", "0"),
        ("--seeds", "1001"),
    ],
)
def test_the_reported_bad_flags_exit_2_naming_flag_and_range(flag, value, plan_path, tmp_path):
    err = assert_refused([plan_path, flag, value], tmp_path / "out", f"argument {flag}")
    assert f"allowed {FLAGS[flag].describe()}" in err


def test_combinations_of_flags_are_checked_before_the_plan_is_read(tmp_path):
    out = tmp_path / "out"
    missing = str(tmp_path / "no.plan.json")  # never reached: the flags are refused first
    err = assert_refused([missing, "--control-hz", "70"], out, "--control-hz 70 Hz")
    assert "does not divide --rate-hz 200 Hz" in err and "allowed a divisor" in err
    err = assert_refused([missing, "--seed0", str(SEED_MAX), "--seeds", "2"], out, "--seed0")
    assert str(SEED_MAX) in err


def test_out_onto_a_file_or_under_one_is_refused(plan_path, tmp_path):
    a_file = tmp_path / "results.png"
    a_file.write_bytes(b"not a directory")
    for out in (a_file, a_file / "plots"):
        code, err = run_sim([plan_path, "--seeds", "1", "--out", str(out)])
        assert code == 2 and "--out" in err and "is a file, not a directory" in err
        assert "Traceback" not in err
    assert a_file.read_bytes() == b"not a directory"
