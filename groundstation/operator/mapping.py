"""Gamepad mapping files (TOML): buttons, combos (optionally held), D-pad, stick bindings.

The default, `xbox.toml` beside this module, documents the format and an Xbox pad's numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from groundstation.operator.commands import Command
from groundstation.tomlfile import is_finite_number, read_toml

DEFAULT_MAPPING_PATH = Path(__file__).with_name("xbox.toml")
_HAT_DIRECTIONS = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}
_TOP_KEYS = {"name", "buttons", "combos", "hat", "axes", "sticks"}
MAX_BINDINGS = 64  # per table or array


@dataclass(frozen=True)
class Combo:
    """Buttons pressed together; with `hold_s` > 0 they must stay down that long (s)."""

    buttons: frozenset[int]
    command: Command
    hold_s: float = 0.0


@dataclass(frozen=True)
class AxisBinding:
    """An axis pushed past the threshold in `direction` (+1 or −1) fires `command` once."""

    axis: int
    direction: int
    command: Command


@dataclass(frozen=True)
class GamepadMapping:
    name: str
    buttons: dict[int, Command]
    combos: tuple[Combo, ...]
    hat: dict[tuple[int, int], Command]
    axes: tuple[AxisBinding, ...]
    dead_zone: float
    threshold: float


def load_mapping(path: str | Path = DEFAULT_MAPPING_PATH) -> GamepadMapping:
    """Read and validate a mapping file; errors name the file, the field and what is allowed."""
    path = Path(path)
    src = str(path)
    doc = read_toml(path, "gamepad mapping file", ValueError)

    def button_index(value, field: str) -> int:
        try:
            index = int(value) if not isinstance(value, float) else -1
        except (TypeError, ValueError):
            index = -1
        if not 0 <= index <= 63 or isinstance(value, bool):
            raise ValueError(f"{src}: field {field}: {value!r}: allowed a button index 0..63")
        return index

    def command(value, field: str) -> Command:
        return Command.parse(str(value), f"{src}: field {field}")

    def part(key: str, kind: type):
        value = doc.get(key, kind())
        if not isinstance(value, kind) or len(value) > MAX_BINDINGS:
            shape = "table" if kind is dict else "array of tables"
            raise ValueError(f"{src}: field {key}: allowed a {shape} of at most {MAX_BINDINGS}")
        if kind is list and not all(isinstance(v, dict) for v in value):
            raise ValueError(f"{src}: field {key}: allowed an array of tables [[{key}]]")
        return value

    if unknown := sorted(set(doc) - _TOP_KEYS):
        raise ValueError(f"{src}: unknown field(s) {unknown}; allowed {sorted(_TOP_KEYS)}")
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not 0 < len(name) <= 64:
        raise ValueError(f"{src}: field name: allowed a string of 1 to 64 characters")
    buttons = {
        button_index(k, f"buttons.{k}"): command(v, f"buttons.{k}")
        for k, v in part("buttons", dict).items()
    }
    combos = []
    for i, raw in enumerate(part("combos", list)):
        field = f"combos[{i}]"
        pressed = raw.get("buttons", [])
        if not isinstance(pressed, list) or not 2 <= len(pressed) <= 8:
            raise ValueError(f"{src}: field {field}.buttons: allowed a list of 2 to 8 buttons")
        hold = raw.get("hold_s", 0.0)
        if not is_finite_number(hold) or not 0.0 <= hold <= 10.0:
            raise ValueError(f"{src}: field {field}.hold_s: {hold!r}: allowed [0, 10] s")
        combos.append(
            Combo(
                frozenset(button_index(b, f"{field}.buttons") for b in pressed),
                command(raw.get("command"), f"{field}.command"),
                float(hold),
            )
        )
    hat = {}
    for direction, value in part("hat", dict).items():
        if direction not in _HAT_DIRECTIONS:
            raise ValueError(f"{src}: field hat.{direction}: allowed {sorted(_HAT_DIRECTIONS)}")
        hat[_HAT_DIRECTIONS[direction]] = command(value, f"hat.{direction}")
    axes = []
    for i, raw in enumerate(part("axes", list)):
        field = f"axes[{i}]"
        axis, direction = raw.get("axis"), raw.get("direction")
        if not isinstance(axis, int) or isinstance(axis, bool) or not 0 <= axis <= 15:
            raise ValueError(f"{src}: field {field}.axis: {axis!r}: allowed 0..15")
        if isinstance(direction, bool) or direction not in (-1, 1):
            raise ValueError(f"{src}: field {field}.direction: {direction!r}: allowed -1 or 1")
        axes.append(AxisBinding(axis, direction, command(raw.get("command"), f"{field}.command")))
    sticks = part("sticks", dict)
    if unknown := sorted(set(sticks) - {"dead_zone", "threshold"}):
        raise ValueError(f"{src}: field sticks: unknown {unknown}; allowed dead_zone, threshold")
    dead_zone = sticks.get("dead_zone", 0.25)
    threshold = sticks.get("threshold", 0.75)
    if not is_finite_number(dead_zone) or not 0.0 <= dead_zone < 1.0:
        raise ValueError(f"{src}: field sticks.dead_zone: {dead_zone!r}: allowed [0, 1)")
    if not is_finite_number(threshold) or not dead_zone < threshold <= 1.0:
        raise ValueError(f"{src}: field sticks.threshold: {threshold!r}: allowed ({dead_zone}, 1]")
    return GamepadMapping(
        name,
        buttons,
        tuple(combos),
        hat,
        tuple(axes),
        float(dead_zone),
        float(threshold),
    )
