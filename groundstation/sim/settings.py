"""The allowed range of every simulation setting, stated once.

`groundstation sim` checks its flags and `groundstation study` its study file against these
before any work starts: a value outside (NaN and ±∞ included) is refused with the flag or
field, the value and the range, and nothing is flown or written.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

SEED_MAX = 2**32 - 1  # the last seed of a run of seeds


class SettingError(ValueError):
    """A setting outside its allowed range; the message names what and the range."""


@dataclass(frozen=True)
class Bound:
    """An allowed range [lo, hi] (lo excluded if `lo_open`), of integers or finite floats."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        left = "(" if self.lo_open else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in {left}{_num(self.lo)}, {_num(self.hi)}]{unit}"

    def check(self, value: object, name: str) -> float | int:
        """`value` if allowed (an int stays an int); SettingError naming `name` otherwise."""
        ok_type = isinstance(value, int) if self.integer else isinstance(value, int | float)
        if isinstance(value, bool) or not ok_type:
            raise SettingError(f"{name} = {value!r}: allowed {self.describe()}")
        v = value if self.integer else float(value)
        if not math.isfinite(v) or v < self.lo or v > self.hi or (self.lo_open and v == self.lo):
            raise SettingError(f"{name} = {value!r}: allowed {self.describe()}")
        return v

    def flag(self) -> Callable[[str], float | int]:
        """An argparse `type` that parses a flag's text and checks it (argparse names it)."""

        def parse(text: str) -> float | int:
            try:
                return self.check(int(text) if self.integer else float(text), text)
            except ValueError:  # not a number, or outside (SettingError is a ValueError)
                raise argparse.ArgumentTypeError(f"{text!r}: allowed {self.describe()}") from None

        return parse


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


SIM_SEEDS = Bound(1, 1000, integer=True)
STUDY_SEEDS = Bound(1, 10_000, integer=True)
SEED0 = Bound(0, SEED_MAX, integer=True)
GUST_SIGMA_MPS = Bound(0.0, 20.0, "m/s")
GUST_HOLD_S = Bound(0.0, 60.0, "s (0: redrawn every integration step)")
RATE_HZ = Bound(200.0, 2000.0, "Hz")
CONTROL_HZ = Bound(0.0, 2000.0, "Hz, a divisor of the integration rate", lo_open=True)
TERMINAL_WEIGHT = Bound(1.0, 1e6)


# One call integrates at most this many flight-steps, about 1 GB of flight history (the
# measurement: docs/DECISIONS.md, 2026-12-15).
BATCH_FLIGHT_STEPS_MAX = 2_500_000


def flight_steps(duration_s: float, rate_hz: float) -> int:
    """Rows of one flight's history: the integration steps plus the end state."""
    return round(duration_s * rate_hz) + 1


def seeds_per_batch_max(duration_s: float, rate_hz: float, rate_name: str) -> int:
    """How many flights of `duration_s` at `rate_hz` one call may integrate together;
    SettingError (naming the rate) if not even one fits."""
    steps = flight_steps(duration_s, rate_hz)
    if steps > BATCH_FLIGHT_STEPS_MAX:
        raise SettingError(
            f"{rate_name} {rate_hz:g} Hz over {duration_s:g} s is {steps} steps a flight; "
            f"allowed at most {BATCH_FLIGHT_STEPS_MAX} (about 1 GB of flight history)"
        )
    return BATCH_FLIGHT_STEPS_MAX // steps


def check_seed_range(seed0: int, seeds: int, seeds_name: str) -> None:
    """The last seed seed0 + seeds − 1 must not pass SEED_MAX (the message starts at seed0's
    value: the caller puts seed0's name before it)."""
    if seed0 + seeds - 1 > SEED_MAX:
        raise SettingError(
            f"{seed0} with {seeds_name} {seeds}: the last seed {seed0 + seeds - 1} passes "
            f"{SEED_MAX}; allowed a last seed ≤ {SEED_MAX}"
        )


def check_control_rate(control_hz: float | None, rate_hz: float, rate_name: str) -> None:
    """The control rate must divide the integration rate, a whole number of steps a tick
    (the message starts at the control rate's value: the caller puts its name before it)."""
    if control_hz is None:
        return
    ratio = rate_hz / control_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise SettingError(
            f"{control_hz:g} Hz does not divide {rate_name} {rate_hz:g} Hz ({ratio:.4g} steps "
            f"a tick); allowed a divisor of it"
        )


def check_output_dir(path: Path, name: str) -> None:
    """`path` is a directory, or one that can be made: its nearest existing ancestor is a
    writable directory and nothing on the way is a file. Nothing is created here."""
    if path.exists() and not path.is_dir():
        raise SettingError(f"{name} {path}: is a file, not a directory")
    ancestor = path
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise SettingError(f"{name} {path}: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise SettingError(f"{name} {path}: {ancestor} is not writable")
