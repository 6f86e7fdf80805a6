"""Reading the project's input files (missions, fleet, gamepad mapping, scripts, parameter
files) with one kind of error: the file's path, what it should have been, and what went wrong.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

MAX_INPUT_BYTES = 1_000_000  # every hand-written input file is far smaller; none is read past


def is_finite_number(value) -> bool:
    """A real number (int or float, not a bool or a string) that is finite as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range
        return False


def read_bytes(
    path: str | Path, what: str, error: type[Exception], max_bytes: int = MAX_INPUT_BYTES
) -> bytes:
    """The file at `path`, at most `max_bytes`, or `error` naming the file and `what` it is."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError as exc:
        raise error(f"{path}: no such {what}") from exc
    except IsADirectoryError as exc:
        raise error(f"{path}: is a directory, expected a {what}") from exc
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror}") from exc
    if len(data) > max_bytes:
        raise error(f"{path}: larger than {max_bytes} bytes; not a {what}")
    return data


def read_text(path: str | Path, what: str, error: type[Exception]) -> str:
    """The UTF-8 text at `path`, at most MAX_INPUT_BYTES, or `error` naming the file."""
    data = read_bytes(path, what, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}); not a {what}") from exc


def read_toml(path: str | Path, what: str, error: type[Exception]) -> dict:
    """The document at `path`, or `error("<path>: no such <what>" / "not valid TOML: …")`."""
    text = read_text(path, what, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from exc
