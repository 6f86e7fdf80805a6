"""Files written whole or not at all (plans, fleet files, study results)."""

from __future__ import annotations

import os
import stat

import pytest

from groundstation import atomicfile
from groundstation.atomicfile import write_atomic


def test_a_write_replaces_the_file_whole_with_its_mode(tmp_path):
    path = tmp_path / "sub" / "fleet.toml"
    write_atomic(path, "first\n", 0o640)
    write_atomic(path, b"second\n", 0o640)
    assert path.read_text() == "second\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 & ~_umask()
    assert sorted(p.name for p in path.parent.iterdir()) == ["fleet.toml"]


def test_a_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "plan.json"
    write_atomic(path, "old")

    def refuse(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(atomicfile.os, "replace", refuse)
    with pytest.raises(OSError, match="disk full"):
        write_atomic(path, "new")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["plan.json"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
