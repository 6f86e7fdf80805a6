"""The house's shape, kept: the mission runner small, its functions and classes readable."""

from __future__ import annotations

import ast
from pathlib import Path

GROUNDSTATION = Path(__file__).resolve().parents[1] / "groundstation"
MISSION = GROUNDSTATION / "mission"
RUNNER_MAX_LINES = 300
FUNCTION_MAX_LINES = 60
CLASS_MAX_ATTRIBUTES = 15


def _attributes(cls: ast.ClassDef) -> set[str]:
    """Fields declared in the class body and `self.x = …` anywhere in its methods."""
    names = {
        s.target.id
        for s in cls.body
        if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)
    }
    for node in ast.walk(cls):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.ctx, ast.Store)
            and isinstance(node.value, ast.Name)
            and node.value.id == "self"
        ):
            names.add(node.attr)
    return names


def _definitions(package: Path):
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            yield path.relative_to(GROUNDSTATION.parent), node


def test_the_runner_stays_small():
    lines = len((MISSION / "runner.py").read_text().splitlines())
    assert lines <= RUNNER_MAX_LINES, f"mission/runner.py has {lines} lines"


def test_no_function_of_the_mission_is_long_and_no_class_holds_too_much():
    long = [
        f"{path}:{node.lineno} {node.name}: {node.end_lineno - node.lineno + 1} lines"
        for path, node in _definitions(MISSION)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno - node.lineno + 1 > FUNCTION_MAX_LINES
    ]
    crowded = [
        f"{path}:{node.lineno} {node.name}: {len(_attributes(node))} attributes"
        for path, node in _definitions(MISSION)
        if isinstance(node, ast.ClassDef) and len(_attributes(node)) > CLASS_MAX_ATTRIBUTES
    ]
    assert not long, f"over {FUNCTION_MAX_LINES} lines: {long}"
    assert not crowded, f"over {CLASS_MAX_ATTRIBUTES} attributes: {crowded}"
