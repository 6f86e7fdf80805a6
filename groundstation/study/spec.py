"""Study files (TOML): which plans, controllers, references, gusts and seeds a study flies.

The study is the product of the lists; each combination (a :class:`Cell`) is flown `seeds`
times. The format is documented in studies/README.md. Every error names the file, the field
and the allowed range, and the whole file (the plan and mission files it names included) is
checked before anything is flown.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from groundstation.control.factory import CONTROLLER_KINDS, REFERENCE_KINDS
from groundstation.control.sweep import DEFAULT_TERMINAL_WEIGHT, GAIN_LAWS, WEIGHT_SETS
from groundstation.planning.mission import Mission, MissionError, load_mission
from groundstation.planning.planfile import Plan, PlanError, load_plan
from groundstation.sim.settings import (
    BATCH_FLIGHT_STEPS_MAX,
    CONTROL_HZ,
    GUST_HOLD_S,
    GUST_SIGMA_MPS,
    RATE_HZ,
    SEED0,
    STUDY_SEEDS,
    TERMINAL_WEIGHT,
    Bound,
    SettingError,
    check_control_rate,
    check_seed_range,
    seeds_per_batch_max,
)
from groundstation.tomlfile import read_toml

REFERENCE_CHOICES = ("default", *REFERENCE_KINDS)  # default: the controller's own
SEEDS_PER_TASK = Bound(1, 1000, integer=True)
LIST_MAX = 32  # entries in any one list of a study file
RUNS_MAX = 200_000  # flights in one study
_TOP = {
    "plans",
    "missions",
    "controllers",
    "references",
    "gust_sigma_mps",
    "gust_hold_s",
    "seeds",
    "seed0",
    "seeds_per_task",
    "sim",
}
_SIM = {"rate_hz", "control_hz", "weights", "gains", "terminal_weight"}
_REQUIRED = object()  # a field with no default


class StudyError(ValueError):
    """A study file that cannot be run as written."""


@dataclass(frozen=True)
class Cell:
    """One combination of the study: plan name, controller, reference tracked (resolved:
    optimal or initial), gust σ per axis (m/s) and hold (s, 0: redrawn every step)."""

    plan: str
    controller: str
    reference: str
    gust_sigma_mps: float
    gust_hold_s: float


@dataclass(frozen=True)
class SimSettings:
    """How every flight of a study is simulated (see `groundstation sim`)."""

    rate_hz: float = 200.0
    control_hz: float | None = None
    weights: str = "paper"
    gains: str = "bryson"
    terminal_weight: float = DEFAULT_TERMINAL_WEIGHT


@dataclass(frozen=True, eq=False)
class Study:
    """A checked study file. `plans` are loaded plan files and `missions` loaded mission
    files still to be planned, each keyed by its file's own name (stem)."""

    source: str
    plans: dict[str, Plan]
    missions: dict[str, Mission]
    controllers: tuple[str, ...]
    references: tuple[str, ...]
    gust_sigmas_mps: tuple[float, ...]
    gust_holds_s: tuple[float, ...]
    seeds: int
    seed0: int
    seeds_per_task: int
    sim: SimSettings

    @property
    def plan_names(self) -> tuple[str, ...]:
        return (*self.plans, *self.missions)

    def cells(self) -> tuple[Cell, ...]:
        """The product in file order (plans, then missions); a reference that resolves to the
        same one for a controller ("default" and its own) is flown once."""
        out: dict[Cell, None] = {}
        for name, ctrl, ref, sigma, hold in itertools.product(
            self.plan_names,
            self.controllers,
            self.references,
            self.gust_sigmas_mps,
            self.gust_holds_s,
        ):
            out[Cell(name, ctrl, resolve_reference(ctrl, ref), sigma, hold)] = None
        return tuple(out)

    @property
    def seed_list(self) -> range:
        return range(self.seed0, self.seed0 + self.seeds)

    @property
    def runs(self) -> int:
        return len(self.cells()) * self.seeds


def resolve_reference(controller: str, reference: str) -> str:
    """ "default" is the controller's own reference: optimal for ldp, initial for baseline."""
    if reference != "default":
        return reference
    return "optimal" if controller == "ldp" else "initial"


def load_study(path: str | Path) -> Study:
    """Read and check a study file and the plan and mission files it names."""
    path = Path(path)
    if path.is_dir():
        raise StudyError(f"{path}: is a directory, not a study file")
    try:
        doc = read_toml(path, "study file", StudyError)
    except UnicodeDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML: not UTF-8 text ({exc.reason})") from exc
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the study file: {exc.strerror}") from exc
    return parse_study(doc, str(path), path.parent)


def parse_study(doc: dict, source: str, base_dir: Path) -> Study:
    """A study from its TOML document; plan and mission paths are relative to `base_dir`."""
    fields = _Fields(source, doc, "")
    fields.check_known(_TOP)
    plan_paths = fields.string_list("plans", required=False)
    mission_paths = fields.string_list("missions", required=False)
    if not plan_paths and not mission_paths:
        raise fields.error("plans", "missing; at least one plan or mission file is required")
    plans: dict[str, Plan] = {}
    missions: dict[str, Mission] = {}
    for i, rel in enumerate(plan_paths):
        file = _existing_file(fields, f"plans[{i}]", base_dir / rel)
        name = file.name.removesuffix(".plan.json")
        _unique_name(fields, f"plans[{i}]", name, plans, missions)
        try:
            plans[name] = load_plan(file)
        except PlanError as exc:
            raise fields.error(f"plans[{i}]", str(exc)) from exc
    for i, rel in enumerate(mission_paths):
        file = _existing_file(fields, f"missions[{i}]", base_dir / rel)
        _unique_name(fields, f"missions[{i}]", file.stem, plans, missions)
        try:
            missions[file.stem] = load_mission(file)
        except MissionError as exc:
            raise fields.error(f"missions[{i}]", str(exc)) from exc
    controllers = tuple(fields.string_list("controllers", choices=CONTROLLER_KINDS))
    references = tuple(
        fields.string_list("references", choices=REFERENCE_CHOICES, default=["default"])
    )
    sigmas = fields.number_list("gust_sigma_mps", GUST_SIGMA_MPS)
    holds = fields.number_list("gust_hold_s", GUST_HOLD_S, default=[0.0])
    seeds = fields.number("seeds", STUDY_SEEDS)
    seed0 = fields.number("seed0", SEED0, 0)
    per_task = fields.number("seeds_per_task", SEEDS_PER_TASK, 25)
    try:
        check_seed_range(seed0, seeds, "seeds")
    except SettingError as exc:
        raise fields.error("seed0", str(exc)) from exc
    study = Study(
        source,
        plans,
        missions,
        controllers,
        references,
        sigmas,
        holds,
        seeds,
        seed0,
        per_task,
        _sim_settings(source, doc.get("sim", {})),
    )
    for name, duration_s in [
        *((n, p.duration_s) for n, p in plans.items()),
        *((n, m.duration_s) for n, m in missions.items()),
    ]:
        try:
            fits = seeds_per_batch_max(duration_s, study.sim.rate_hz, "sim.rate_hz")
        except SettingError as exc:
            raise fields.error("sim.rate_hz", f"{name}: {exc}") from None
        if per_task > fits:
            raise fields.error(
                "seeds_per_task",
                f"{per_task}: {name} ({duration_s:g} s at {study.sim.rate_hz:g} Hz) allows at "
                f"most {fits} flights a task (at most {BATCH_FLIGHT_STEPS_MAX} flight-steps, "
                f"about 1 GB)",
            )
    if study.runs > RUNS_MAX:
        raise fields.error(
            "seeds",
            f"{len(study.cells())} combinations × {seeds} seeds = {study.runs} flights; "
            f"allowed at most {RUNS_MAX}",
        )
    return study


def _sim_settings(source: str, table: object) -> SimSettings:
    if not isinstance(table, dict):
        raise StudyError(f"{source}: field sim: must be a table of {sorted(_SIM)}")
    fields = _Fields(source, table, "sim.")
    fields.check_known(_SIM)
    rate = fields.number("rate_hz", RATE_HZ, 200.0)
    control = fields.number("control_hz", CONTROL_HZ, None)
    try:
        check_control_rate(control, rate, "sim.rate_hz")
    except SettingError as exc:
        raise fields.error("control_hz", str(exc)) from exc
    return SimSettings(
        rate_hz=rate,
        control_hz=control,
        weights=fields.choice("weights", WEIGHT_SETS, "paper"),
        gains=fields.choice("gains", GAIN_LAWS, "bryson"),
        terminal_weight=fields.number("terminal_weight", TERMINAL_WEIGHT, DEFAULT_TERMINAL_WEIGHT),
    )


def _existing_file(fields: _Fields, key: str, path: Path) -> Path:
    if not path.exists():
        raise fields.error(key, f"{path}: no such file")
    if not path.is_file():
        raise fields.error(key, f"{path}: not a file")
    return path


def _unique_name(fields: _Fields, key: str, name: str, *taken: dict) -> None:
    if any(name in t for t in taken):
        raise fields.error(key, f"a second file named {name!r}; each plan or mission needs its own")


class _Fields:
    """Typed, range-checked fields of one table of the study file."""

    def __init__(self, source: str, table: object, prefix: str) -> None:
        self.source, self.prefix = source, prefix
        self.table = table if isinstance(table, dict) else {}

    def error(self, key: str, message: str) -> StudyError:
        return StudyError(f"{self.source}: field {self.prefix}{key}: {message}")

    def check_known(self, allowed: set[str]) -> None:
        for key in self.table:
            if key not in allowed:
                raise self.error(key, f"unknown field; allowed fields here: {sorted(allowed)}")

    def number(self, key: str, bound: Bound, default: float | int | object | None = _REQUIRED):
        """The field checked against `bound`; `default` if absent, unless it is required."""
        if key not in self.table:
            if default is _REQUIRED:
                raise self.error(key, f"missing; required, {bound.describe()}")
            return default
        try:
            return bound.check(self.table[key], f"{self.table[key]!r}")
        except SettingError:
            raise self.error(key, f"{self.table[key]!r}: allowed {bound.describe()}") from None

    def choice(self, key: str, choices: tuple[str, ...], default: str) -> str:
        value = self.table.get(key, default)
        if value not in choices:
            raise self.error(key, f"{value!r}: allowed one of {list(choices)}")
        return value

    def _list(self, key: str, default: list | None, required: bool, what: str) -> list:
        if key not in self.table:
            if default is None and required:
                raise self.error(key, f"missing; required, a list of 1 to {LIST_MAX} {what}")
            return list(default or [])
        value = self.table[key]
        if not isinstance(value, list) or not 0 < len(value) <= LIST_MAX:
            raise self.error(key, f"{value!r}: allowed a list of 1 to {LIST_MAX} {what}")
        if len({repr(v) for v in value}) != len(value):
            raise self.error(key, f"{value!r}: an entry is repeated; each may appear once")
        return value

    def string_list(
        self,
        key: str,
        choices: tuple[str, ...] | None = None,
        default: list[str] | None = None,
        required: bool = True,
    ) -> list[str]:
        what = f"of {list(choices)}" if choices else "paths (relative to the study file)"
        values = self._list(key, default, required, what)
        for i, v in enumerate(values):
            if not isinstance(v, str) or not v or (choices and v not in choices):
                raise self.error(f"{key}[{i}]", f"{v!r}: allowed {what}")
        return values

    def number_list(self, key: str, bound: Bound, default: list | None = None) -> tuple:
        values = self._list(key, default, True, f"numbers, each {bound.describe()}")
        out = []
        for i, v in enumerate(values):
            try:
                out.append(float(bound.check(v, repr(v))))
            except SettingError:
                raise self.error(f"{key}[{i}]", f"{v!r}: allowed {bound.describe()}") from None
        if len(set(out)) != len(out):
            raise self.error(key, f"{values!r}: an entry is repeated; each may appear once")
        return tuple(out)
