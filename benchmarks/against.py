"""Running a benchmark's measurement on another checkout of the code, in the same run.

`--against DIR` names a checkout of the earlier code (e.g. `git worktree add /tmp/before
<commit>`). The measurement runs in a child process that imports `groundstation` from DIR
(its own `.venv/bin/python` if it has one, else this interpreter) and prints one JSON object.
Only the API both versions share may be used by such a measurement.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def use_code(code_dir: str | None) -> None:
    """In the child: import `groundstation` from `code_dir` (checked)."""
    if code_dir is None:
        return
    sys.path.insert(0, str(Path(code_dir).resolve()))
    import groundstation

    where = Path(groundstation.__file__).resolve()
    if not where.is_relative_to(Path(code_dir).resolve()):
        raise SystemExit(f"--against {code_dir}: groundstation was imported from {where}")


def measure_in(code_dir: str, script: str, args: list[str]) -> dict:
    """Run `script --measure ARGS --code CODE_DIR` against `code_dir`; its JSON output."""
    own = Path(code_dir) / ".venv" / "bin" / "python"
    python = str(own) if own.exists() else sys.executable
    done = subprocess.run(
        [python, script, "--code", code_dir, *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=code_dir,
    )
    if done.returncode != 0:
        raise SystemExit(f"measurement against {code_dir} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])
