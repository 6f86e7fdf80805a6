"""Feed the ground station the bad inputs of issue #12 and print what each one does.

    .venv/bin/python scripts/input_audit.py [--gs PATH/TO/groundstation] [--only SUBSTRING]

Each case runs in a fresh scratch directory holding copies of `missions/` and
`firmware_params/` (so default outputs land there) and prints one row: the exit code, whether
stderr holds a traceback, the files created, changed or removed, and the message's last line.
`--gs` picks the installation to audit (default: this checkout's `.venv/bin/groundstation`),
so the same cases can be run against another checkout for a before/after table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MEMORY_LIMIT_KB = 3_000_000  # a runaway input is cut off here rather than swapping the VM
TIMEOUT_S = 150


@dataclass(frozen=True)
class Case:
    """One bad input: a label, how to make its files in the scratch dir, the argv."""

    label: str
    argv: list[str]
    prepare: Callable[[Path], None] = lambda _: None


def _write(rel: str, text: str | bytes) -> Callable[[Path], None]:
    def prepare(d: Path) -> None:
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(text if isinstance(text, bytes) else text.encode())

    return prepare


def _both(*steps: Callable[[Path], None]) -> Callable[[Path], None]:
    def prepare(d: Path) -> None:
        for s in steps:
            s(d)

    return prepare


def _edited_plan(rel: str, edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def prepare(d: Path) -> None:
        doc = json.loads((d / "missions/plans/hardware.plan.json").read_text())
        edit(doc)
        (d / rel).write_text(json.dumps(doc))

    return prepare


def _set_tension(doc: dict) -> None:
    doc["trajectory"]["u"][40][2] = 50.0


def _move_final(doc: dict) -> None:
    doc["trajectory"]["x"][-1][0] += 10.0


def _old_version(doc: dict) -> None:
    doc["version"] = 1
    doc.pop("content_sha256", None)


def _fleet_with(old: str, new: str) -> Callable[[Path], None]:
    def prepare(d: Path) -> None:
        text = (d / "missions/fleet.toml").read_text()
        (d / "missions/bad-fleet.toml").write_text(text.replace(old, new, 1))

    return prepare


def _three_vehicle_fleet(d: Path) -> None:
    text = (d / "missions/fleet.toml").read_text()
    (d / "missions/bad-fleet.toml").write_text(text[: text.rindex("[[vehicles]]")])


def _corrupt_log(d: Path) -> None:
    subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from groundstation.flightlog.synthetic import "
            "write_synthetic_flight as w; w(sys.argv[1], duration_s=4.0)",
            str(d / "f.mcap"),
        ],
        check=True,
        cwd=ROOT,
    )
    data = bytearray((d / "f.mcap").read_bytes())
    for i in range(400, len(data) // 2, 97):
        data[i] ^= 0x5A
    (d / "f.mcap").write_bytes(bytes(data))


MISSION = """name = "{name}"
start = "A"
[waypoints]
A = [0.0, 0.0, 0.0]
B = [1.5, 1.8, -0.9]
[[segments]]
to = "B"
duration_s = 5.0
"""
MANY_CABLES = MISSION.format(name="many") + "[model]\nattachments_body_m = [{}]\n".format(
    ", ".join("[0.1, 0.1, -0.2]" for _ in range(1000))
)
MANY_NODES = (
    MISSION.format(name="nodes")
    + "points = 1000\n"
    + "".join(
        f'[[segments]]\nto = "{"AB"[k % 2]}"\nduration_s = 5.0\npoints = 1000\n' for k in range(399)
    )
)
PLAN = "missions/plans/hardware.plan.json"
FLY = ["fly", "--headless", "--mock"]

CASES = [
    Case("mission: 1000 cables", ["plan", "many.toml"], _write("many.toml", MANY_CABLES)),
    Case(
        "mission: 400 segments of 1000 points",
        ["plan", "nodes.toml"],
        _write("nodes.toml", MANY_NODES),
    ),
    Case(
        "mission: name = '../../escaped'",
        ["plan", "esc.toml"],
        _write("esc.toml", MISSION.format(name="../../escaped")),
    ),
    Case("mission: undecodable bytes", ["plan", "bin.toml"], _write("bin.toml", b"\xff\xfe\x00")),
    Case("mission: a directory", ["plan", "missions"]),
    Case(
        "mission: mass_kg = 'heavy'",
        ["plan", "heavy.toml"],
        _write("heavy.toml", MISSION.format(name="h") + '[model]\nmass_kg = "heavy"\n'),
    ),
    Case("plan -o onto a directory", ["plan", "missions/paper-tf5.toml", "-o", "missions"]),
    Case("plan --warm a directory", ["plan", "missions/paper-tf5.toml", "--warm", "missions"]),
    Case("plan: written file mode", ["plan", "missions/paper-tf5.toml", "-o", "out.plan.json"]),
    Case("plan file: a directory (fly)", [*FLY, "--plan", "missions"]),
    Case("plan file: a directory (sim)", ["sim", "missions", "--seeds", "1"]),
    Case(
        "edited plan: one tension 50 N (sim)",
        ["sim", "t50.plan.json", "--seeds", "1"],
        _edited_plan("t50.plan.json", _set_tension),
    ),
    Case(
        "edited plan: one tension 50 N (fly)",
        [*FLY, "--plan", "t50.plan.json"],
        _edited_plan("t50.plan.json", _set_tension),
    ),
    Case(
        "edited plan: one tension 50 N (--warm)",
        ["plan", "missions/hardware.toml", "-o", "w.plan.json", "--warm", "t50.plan.json"],
        _edited_plan("t50.plan.json", _set_tension),
    ),
    Case(
        "edited plan: final state +10 m (sim)",
        ["sim", "end.plan.json", "--seeds", "1"],
        _edited_plan("end.plan.json", _move_final),
    ),
    Case(
        "edited plan: final state +10 m (fly)",
        [*FLY, "--plan", "end.plan.json"],
        _edited_plan("end.plan.json", _move_final),
    ),
    Case(
        "plan: older schema version (fly)",
        [*FLY, "--plan", "v1.plan.json"],
        _edited_plan("v1.plan.json", _old_version),
    ),
    Case(
        "fleet: url port 99999 (params)",
        ["params", "check", "missions/bad-fleet.toml"],
        _fleet_with("0.0.0.0:14540", "0.0.0.0:99999"),
    ),
    Case(
        "fleet: url port 99999 (fly)",
        ["fly", "--headless", "--fleet", "missions/bad-fleet.toml", "--plan", PLAN],
        _fleet_with("0.0.0.0:14540", "0.0.0.0:99999"),
    ),
    Case(
        "fleet: two vehicles on one listening port (fly)",
        ["fly", "--headless", "--fleet", "missions/bad-fleet.toml", "--plan", PLAN],
        _fleet_with("0.0.0.0:14541", "127.0.0.1:14540"),
    ),
    Case(
        "fleet: three vehicles for the four-cable payload (fly --mock)",
        ["fly", "--headless", "--mock", "--mock-fleet", "missions/bad-fleet.toml", "--plan", PLAN],
        _three_vehicle_fleet,
    ),
    Case(
        "fleet: unknown key in [[vehicles]]",
        ["params", "check", "missions/bad-fleet.toml"],
        _fleet_with("cable = 1\n", "cable = 1\ncolour = 'red'\n"),
    ),
    Case(
        "fleet: airframe.mass_kg = nan",
        ["params", "check", "missions/bad-fleet.toml"],
        _fleet_with("mass_kg = 1.5", "mass_kg = nan"),
    ),
    Case(
        "fleet: garbage bytes", ["params", "check", "junk.toml"], _write("junk.toml", b"\x00\xff")
    ),
    Case("params --timeout -1", ["params", "check", "missions/fleet.toml", "--timeout", "-1"]),
    Case(
        "params file: value nan",
        ["params", "check", "missions/bad-fleet.toml"],
        _both(
            _write("v1.params", "1\t1\tNAV_RCL_ACT\tnan\t9\n"),
            _fleet_with('"../firmware_params/vehicle1.params"', '"../v1.params"'),
        ),
    ),
    Case("report: missing log", ["report", "nothing.mcap"]),
    Case("report: corrupted MCAP", ["report", "f.mcap"], _corrupt_log),
    Case("report --grid-dt nan", ["report", "f.mcap", "--grid-dt", "nan"]),
    Case(
        "script: sleep nan",
        [*FLY, "--plan", PLAN, "--script", "s.txt"],
        _write("s.txt", "TAKE_OFF\nsleep nan\n"),
    ),
    Case("script: a directory", [*FLY, "--plan", PLAN, "--script", "missions"]),
    Case(
        "gamepad mapping: undecodable",
        ["fly", "--mock", "--plan", PLAN, "--gamepad-mapping", "pad.toml"],
        _write("pad.toml", b"\xff"),
    ),
    Case("fault spec: value nan", [*FLY, "--plan", PLAN, "--mock-fault", "gust:value=nan"]),
    Case("fly --rate nan", [*FLY, "--plan", PLAN, "--rate", "nan"]),
    Case("mock --physics-rate nan", ["mock", "--physics-rate", "nan"]),
    Case("mock --base-port 99999", ["mock", "--base-port", "99999"]),
    Case("mock --vehicles 100000", ["mock", "--vehicles", "100000"]),
    Case("sim --gust nan", ["sim", PLAN, "--seeds", "1", "--gust", "nan"]),
    Case("sim --gust inf", ["sim", PLAN, "--seeds", "1", "--gust", "inf"]),
    Case("sim --rate-hz nan", ["sim", PLAN, "--seeds", "1", "--rate-hz", "nan"]),
    Case("sim --control-hz 0", ["sim", PLAN, "--seeds", "1", "--control-hz", "0"]),
    Case("sim --seed0 -5", ["sim", PLAN, "--seeds", "1", "--seed0", "-5"]),
    Case("sim --out onto a file", ["sim", PLAN, "--seeds", "1", "--out", "missions/fleet.toml"]),
]


def _tree(d: Path) -> dict[str, tuple[int, int, int]]:
    out = {}
    for p in d.rglob("*"):
        if p.is_file():
            st = p.stat()
            out[str(p.relative_to(d))] = (st.st_mtime_ns, st.st_size, st.st_mode & 0o777)
    return out


def _touched(before: dict, after: dict) -> list[str]:
    rows = []
    for k in sorted(set(before) | set(after)):
        if k not in before:
            rows.append(f"+{k} ({oct(after[k][2])[2:]})")
        elif k not in after:
            rows.append(f"-{k}")
        elif before[k] != after[k]:
            rows.append(f"~{k}")
    return rows


def run_case(gs: Path, case: Case) -> dict:
    """Run one case with the installation `gs` on copies of its own checkout's files."""
    root = gs.parents[2]
    with tempfile.TemporaryDirectory(prefix="audit") as tmp:
        work = Path(tmp) / "a" / "b" / "work"  # '../../escaped' stays inside tmp
        work.mkdir(parents=True)
        for sub in ("missions", "firmware_params"):
            shutil.copytree(root / sub, work / sub)
        case.prepare(work)
        before = _tree(Path(tmp))
        env = os.environ | {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
        limit = f'ulimit -v {MEMORY_LIMIT_KB}; exec "$@"'
        try:
            proc = subprocess.run(
                ["bash", "-c", limit, "gs", str(gs), *case.argv],
                cwd=work,
                env=env,
                capture_output=True,
                text=True,
                timeout=TIMEOUT_S,
                stdin=subprocess.DEVNULL,
            )
            code, err, out = str(proc.returncode), proc.stderr, proc.stdout
        except subprocess.TimeoutExpired as exc:
            code = f"timeout {TIMEOUT_S}s"
            err = (exc.stderr or b"").decode(errors="replace")
            out = (exc.stdout or b"").decode(errors="replace")
        touched = _touched(before, _tree(Path(tmp)))
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    if not lines:
        lines = [ln for ln in out.strip().splitlines() if ln.strip()][-1:] or [""]
    return {
        "case": case.label,
        "exit": code,
        "traceback": "Traceback" in err,
        "touched": touched,
        "message": lines[-1][:300],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gs", type=Path, default=ROOT / ".venv" / "bin" / "groundstation")
    parser.add_argument("--only", default="", help="run the cases whose label holds this")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args()
    for case in CASES:
        if args.only not in case.label:
            continue
        row = run_case(args.gs.resolve(), case)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            tb = "traceback" if row["traceback"] else "no traceback"
            files = ", ".join(row["touched"]) or "none"
            print(
                f"{row['case']}: exit {row['exit']}, {tb}, files: {files}\n    {row['message']}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
