"""Reading the project's TOML files (missions, fleet, gamepad mapping, scripts) with one kind
of error: the file's path, what it should have been, and what went wrong."""

from __future__ import annotations

import tomllib
from pathlib import Path


def read_toml(path: str | Path, what: str, error: type[Exception]) -> dict:
    """The document at `path`, or `error("<path>: no such <what>" / "not valid TOML: …")`."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise error(f"{path}: no such {what}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from exc
