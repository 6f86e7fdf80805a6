"""One PX4 SITL instance (SIH quadrotor) started from a PX4 build, and the build itself.

A PX4 build is a directory with the `px4` binary and its ROMFS: either the layout of a
packaged SITL (`DIR/bin/px4`, `DIR/etc/init.d-posix/rcS`) or a PX4 source tree's build folder
(`DIR/build/px4_sitl_*/bin/px4`, `…/etc`). `GROUNDSTATION_PX4` names it for the `sitl`
command, `fly --sitl` and the tests.

Instance i is fixed by PX4's startup scripts (its system ID, API and GCS ports:
:mod:`groundstation.px4`); SIH's display link listens on 19450 + i and sends to 19410 + i
(it does not forward other systems' messages); PX4 holds `/tmp/px4_lock-i` and
`/tmp/px4-sock-i`. An instance is taken here only if its ports are free and a lock of this
project's own (`/tmp/groundstation-px4-i.lock`, flock) is ours, so test runs side by side
never share one. Instances stop at 9:
from 10 on, PX4's API link would send to 14550, where every GCS link sends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from groundstation import px4
from groundstation.mock.link import udp_port_free
from groundstation.px4 import (
    MULTILIFT_GPS_PARAMS,
    MULTILIFT_MOCAP_PARAMS,
    MULTILIFT_PARAMS,
    NAVIGATION_PARAMS,
    SIH_PARAMS,
    SIMULATOR_PARAMS,
)

ENV_PX4 = "GROUNDSTATION_PX4"
MAX_INSTANCE = px4.SITL_GCS_SEND_PORT - px4.SITL_API_SEND_PORT - 1  # 9
# Seen in PX4's output once it is up: the startup script is done, and the EKF has a global
# position (home set). "Ready for takeoff!" comes only once a GCS is heard when the
# data-link-loss failsafe is on (NAV_DLL_ACT ≠ 0, as in firmware_params/).
READY_TEXTS = ("Startup script returned successfully", "home set")
PHYSICS = ("sih", "multilift")
# How PX4 is started for each physics: SIH (PX4's own), or an airframe made for an external
# simulator (10016, the quad-X IRIS) whose simulator_mavlink connects to the project's
# lockstep multilift simulator on TCP 4560 + i (groundstation/sitl/hil).
PHYSICS_ENV = {
    "sih": {"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"},
    "multilift": {"PX4_SYS_AUTOSTART": "10016", "PX4_SIM_MODEL": "none_iris"},
}
# The startup script runs `. px4-rc.mavlink` from PATH ("user defined mavlink streams for
# instances can be in PATH"); the run's bin/ comes first, so this one runs: PX4's own links,
# then a side link for the simulator without forwarding (never seen on the fleet's links).
SIDE_LINK_SCRIPT = """#!/bin/sh
# shellcheck disable=SC2154
. {etc}/init.d-posix/px4-rc.mavlink
mavlink start -u $((19450+px4_instance)) -r 400000 -m custom -o $((19410+px4_instance))
"""


# The logger's topic list, beside the fleet's parameter files (firmware_params/): on hardware
# it goes on the SD card as etc/logging/logger_topics.txt, in SITL into each working folder.
LOGGER_TOPICS_FILE = "logger_topics.txt"


class Px4Error(RuntimeError):
    """PX4 SITL cannot be found or started; the message says where and why."""


@dataclass(frozen=True)
class Px4Build:
    """The `px4` binary and the ROMFS (`etc/`) it starts from."""

    binary: Path
    etc: Path

    @classmethod
    def find(cls, directory: str | os.PathLike | None = None) -> Px4Build:
        """The build in `directory`, or in `$GROUNDSTATION_PX4` when None."""
        given = directory if directory is not None else os.environ.get(ENV_PX4)
        if not given:
            raise Px4Error(
                f"no PX4 build given: pass --px4 DIR or set {ENV_PX4} to a PX4 SITL build "
                "(a folder with bin/px4 and etc/, or a PX4 tree with build/px4_sitl_*/)"
            )
        root = Path(given).expanduser().resolve()
        candidates = [root, *sorted(root.glob("build/px4_sitl_*"))]
        for c in candidates:
            binary, etc = c / "bin" / "px4", c / "etc"
            if binary.is_file() and os.access(binary, os.X_OK) and (etc / "init.d-posix").is_dir():
                return cls(binary, etc)
        raise Px4Error(
            f"{root}: not a PX4 SITL build (expected bin/px4, executable, and "
            "etc/init.d-posix/, here or in build/px4_sitl_*/)"
        )

    def command_names(self) -> list[str]:
        """The `px4-NAME` commands the startup script calls (one per module)."""
        return sorted(
            p.name
            for p in self.binary.parent.glob("px4-*")
            if p.name != "px4-alias.sh" and not p.name.endswith(".sh")
        )

    def make_bin(self, directory: Path, physics: str = "sih") -> Path:
        """A `bin/` for the startup script: `px4` and every `px4-NAME` linked to the binary
        (and, for the multilift physics, the simulator's side link: :data:`SIDE_LINK_SCRIPT`).

        The startup script runs each module through its `px4-NAME` link on PATH; a copied
        build can carry those links as plain files, which the shell cannot execute, so they
        are made afresh here."""
        directory.mkdir(parents=True, exist_ok=True)
        for name in ("px4", *self.command_names()):
            link = directory / name
            with contextlib.suppress(FileNotFoundError):
                link.unlink()
            link.symlink_to(self.binary)
        alias = self.binary.parent / "px4-alias.sh"
        if alias.is_file():
            (directory / "px4-alias.sh").write_text(alias.read_text())
        links = directory / "px4-rc.mavlink"
        with contextlib.suppress(FileNotFoundError):
            links.unlink()
        if physics == "multilift":
            links.write_text(SIDE_LINK_SCRIPT.format(etc=self.etc))
        return directory


@dataclass(frozen=True)
class InstancePorts:
    """PX4's fixed UDP ports for instance i (see the module docstring)."""

    instance: int

    @property
    def api_send(self) -> int:
        """Where the API/offboard link sends: the ground station listens here."""
        return px4.SITL_API_SEND_PORT + self.instance

    @property
    def api_listen(self) -> int:
        return px4.SITL_API_LISTEN_PORT + self.instance

    @property
    def gcs_listen(self) -> int:
        return px4.SITL_GCS_LISTEN_PORT + self.instance

    @property
    def display_send(self) -> int:
        """Where SIH's display link sends (no forwarding): the virtual payload listens here."""
        return 19410 + self.instance

    @property
    def display_listen(self) -> int:
        return 19450 + self.instance

    def all(self) -> tuple[int, ...]:
        i = self.instance
        return (
            self.api_send,
            self.api_listen,
            self.gcs_listen,
            self.display_send,
            self.display_listen,
            14280 + i,
            14030 + i,
            13030 + i,
            13280 + i,
        )


class InstanceLock:
    """This process's claim on PX4 instance i (flock; released on close or death)."""

    def __init__(self, instance: int, fd: int) -> None:
        self.instance = instance
        self._fd = fd

    @classmethod
    def try_take(cls, instance: int) -> InstanceLock | None:
        fd = os.open(f"/tmp/groundstation-px4-{instance}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return None
        if not all(udp_port_free(p) for p in InstancePorts(instance).all()) or _px4_running(
            instance
        ):
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
            return None
        return cls(instance, fd)

    def close(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1


def _px4_running(instance: int) -> bool:
    """PX4's own lock on instance i is held (by a PX4 this project did not start)."""
    path = f"/tmp/px4_lock-{instance}"
    if not os.path.exists(path):
        return False
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def take_instances(count: int) -> list[InstanceLock]:
    """`count` free instances (lowest first), or Px4Error naming what is busy."""
    taken: list[InstanceLock] = []
    for i in range(MAX_INSTANCE + 1):
        if len(taken) == count:
            break
        lock = InstanceLock.try_take(i)
        if lock is not None:
            taken.append(lock)
    if len(taken) < count:
        for lock in taken:
            lock.close()
        raise Px4Error(
            f"only {len(taken)} of instances 0–{MAX_INSTANCE} free, {count} needed (another "
            "PX4 or test run holds the rest, or their UDP ports are in use)"
        )
    return taken


def _with_parent_death_signal(argv: list[str]) -> list[str]:
    """`argv` run through util-linux's `setpriv --pdeathsig TERM` where it exists, so PX4 is
    stopped when the thread that started it ends (an orphaned SITL would fly on unseen):
    start it from a thread that lives as long as the vehicle should."""
    setpriv = shutil.which("setpriv")
    return [setpriv, "--pdeathsig", "TERM", *argv] if setpriv else argv


class Px4Instance:
    """PX4 instance `lock.instance` in `work_dir` on `physics` (:data:`PHYSICS`: SIH's
    quadrotor at `home` (lat, lon deg), or the multilift simulator's, which must listen first),
    navigating by `navigation` (:data:`NAVIGATION_PARAMS`), with PX4's own parameter defaults
    otherwise (but :data:`SIMULATOR_PARAMS`, and :data:`SIH_PARAMS` on SIH), logging the
    topics of `logger_topics` (a :data:`LOGGER_TOPICS_FILE`; None: PX4's SDLOG_PROFILE) from
    boot until the first disarm (SITL's SDLOG_MODE 1) into :attr:`log_dir`. PX4 runs in a
    session of its own, so a Ctrl-C at the terminal reaches only the ground station, whose
    SAFETY landing the vehicle must still fly; it gets SIGTERM if the thread that started it
    dies.
    """

    def __init__(
        self,
        build: Px4Build,
        lock: InstanceLock,
        work_dir: Path,
        bin_dir: Path,
        home_lat_lon_deg: tuple[float, float] | None = None,
        navigation: str = "gps",
        physics: str = "sih",
        logger_topics: Path | None = None,
    ) -> None:
        if physics not in PHYSICS:
            raise ValueError(f"physics {physics!r}: allowed {', '.join(PHYSICS)}")
        self.build = build
        self.physics = physics
        self.lock = lock
        self.instance = lock.instance
        self.ports = InstancePorts(self.instance)
        self.system_id = self.instance + 1
        self.work_dir = work_dir
        self.output_path = work_dir / "px4.out"
        self._bin = bin_dir
        self._home = home_lat_lon_deg
        self._boot_params = {**SIMULATOR_PARAMS, **NAVIGATION_PARAMS[navigation]}
        if physics == "sih":
            self._boot_params |= SIH_PARAMS
        if physics == "multilift":
            self._boot_params |= MULTILIFT_PARAMS
            if navigation == "mocap":
                self._boot_params |= MULTILIFT_MOCAP_PARAMS
            else:
                self._boot_params |= MULTILIFT_GPS_PARAMS
        self._logger_topics = logger_topics
        self._proc: subprocess.Popen | None = None

    @property
    def log_dir(self) -> Path:
        """Where PX4's logger writes this instance's ULogs (`log/<date>/<time>.ulg`)."""
        return self.work_dir / "log"

    def start(self) -> Px4Instance:
        self.work_dir.mkdir(parents=True, exist_ok=True)
        if self._logger_topics is not None:
            self._make_etc(self._logger_topics)
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update(
            PATH=f"{self._bin}{os.pathsep}{env.get('PATH', '')}", **PHYSICS_ENV[self.physics]
        )
        if self._home is not None:
            env["PX4_HOME_LAT"], env["PX4_HOME_LON"] = (f"{v:.9f}" for v in self._home)
        env.update({f"PX4_PARAM_{k}": str(v) for k, v in self._boot_params.items()})
        with self.output_path.open("w") as out:
            argv = [
                str(self._bin / "px4"),
                "-d",
                "-i",
                str(self.instance),
                "-w",
                str(self.work_dir),
                str(self.build.etc),
            ]
            self._proc = subprocess.Popen(
                _with_parent_death_signal(argv),
                cwd=self.work_dir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        return self

    def _make_etc(self, logger_topics: Path) -> None:
        """`work_dir/etc`: the build's ROMFS entries linked, and `logging/logger_topics.txt`.

        PX4's logger reads `./etc/logging/logger_topics.txt` (its storage folder is the
        working folder in SITL, the SD card on hardware) in place of SDLOG_PROFILE's topics.
        PX4 links `etc` to the (read-only) build's ROMFS only where no `etc` exists yet, so
        this one, made first, is the one it runs from."""
        etc = self.work_dir / "etc"
        if etc.is_symlink():
            etc.unlink()
        etc.mkdir(exist_ok=True)
        for entry in self.build.etc.iterdir():
            if entry.name == "logging":
                continue
            link = etc / entry.name
            if link.is_symlink() or link.is_file():
                link.unlink()
            if not link.exists():
                link.symlink_to(entry)
        (etc / "logging").mkdir(exist_ok=True)
        shutil.copyfile(logger_topics, etc / "logging" / LOGGER_TOPICS_FILE)

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def output(self) -> str:
        try:
            return self.output_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def ready(self) -> bool:
        """PX4 has started all its modules and set home (GPS and EKF are up)."""
        out = self.output()
        return all(text in out for text in READY_TEXTS)

    def wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.ready():
            if not self.alive():
                raise Px4Error(
                    f"PX4 instance {self.instance} exited ({self._proc.returncode}) before "
                    f"it was up; its output ({self.output_path}):\n{self.output()[-2000:]}"
                )
            if time.monotonic() > deadline:
                raise Px4Error(
                    f"PX4 instance {self.instance}: not ready after {timeout_s:g} s; its "
                    f"output ({self.output_path}):\n{self.output()[-2000:]}"
                )
            time.sleep(0.1)

    def position_valid(self) -> bool:
        """EKF2 has a horizontal and a vertical position (`vehicle_local_position`'s xy_valid
        and z_valid, read with `px4-listener`). Under GPS on the multilift physics PX4 says
        "home set" before that, and a fleet that connected at once found a vehicle not
        armable at its preflight (`docs/DECISIONS.md`, 2026-12-20, GPS fleets)."""
        out = subprocess.run(
            [
                str(self._bin / "px4-listener"),
                "--instance",
                str(self.instance),
                "vehicle_local_position",
                "-n",
                "1",
            ],
            cwd=self.work_dir,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
        fields = dict(line.strip().split(": ", 1) for line in out.splitlines() if ": " in line)
        return fields.get("xy_valid") == "True" and fields.get("z_valid") == "True"

    def wait_position(self, timeout_s: float) -> None:
        """Wait until :meth:`position_valid`, or Px4Error."""
        deadline = time.monotonic() + timeout_s
        while not self.position_valid():
            if not self.alive() or time.monotonic() > deadline:
                raise Px4Error(
                    f"PX4 instance {self.instance}: no valid EKF position after {timeout_s:g} "
                    f"s; its output ({self.output_path}):\n{self.output()[-2000:]}"
                )
            time.sleep(0.3)

    def param(self, name: str) -> float:
        """A parameter's value from PX4's own shell (`px4-param show NAME`)."""
        out = subprocess.run(
            [str(self._bin / "px4-param"), "--instance", str(self.instance), "show", name],
            cwd=self.work_dir,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
        for line in out.splitlines():
            fields = line.split()
            if name in fields and ":" in fields:
                return float(fields[fields.index(":") + 1])
        raise Px4Error(f"PX4 instance {self.instance}: no parameter {name} ({out.strip()!r})")

    def kill(self) -> None:
        """SIGKILL now, as a crash or a power loss would: the vehicle simply goes silent."""
        if self.alive():
            os.killpg(self._proc.pid, signal.SIGKILL)
            self._proc.wait()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after `timeout_s`; frees the instance. Its exit code."""
        if self._proc is not None:
            if self._proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self._proc.pid, signal.SIGTERM)
                try:
                    self._proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(self._proc.pid, signal.SIGKILL)
                    self._proc.wait()
            # A killed PX4 leaves its socket behind; this instance was ours, so it goes.
            with contextlib.suppress(FileNotFoundError):
                os.unlink(f"/tmp/px4-sock-{self.instance}")
        self.lock.close()
        return self._proc.returncode if self._proc is not None else None
