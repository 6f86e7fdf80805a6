"""The packages import one way (scripts/imports.py): no circle, no arrow against the layers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "imports.py"


def _imports():
    spec = importlib.util.spec_from_file_location("imports", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_packages_import_one_way():
    imports = _imports()
    graph = imports.arrows()
    assert imports.circles(graph) == []
    assert imports.against_layers(graph) == []


def test_mission_starts_no_vehicles_and_the_flight_is_assembled_below_the_ui():
    graph = _imports().arrows()
    assert not graph["mission"] & {"mock", "sitl", "tui", "fly"}
    assert "tui" not in graph["fly"]
