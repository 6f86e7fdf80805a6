"""The mock as a child process, so its physics never competes with the caller's GIL.

:class:`MockProcess` starts `python -m groundstation mock …` on the given
:class:`~groundstation.mock.fleet.MockPorts` (default: free ports), waits for its
ready line, and talks to it over the JSON control channel::

    with MockProcess(faults=["arm-refuse:vehicle=2"]) as mock:
        urls = mock.ports.urls()              # udpin:// URLs: vehicles, then the payload
        mock.inject("link-loss:vehicle=1,duration=2")
        mock.trigger_state("HOVER")           # arms faults given as at=HOVER+s
        truth = mock.truth()                  # tensions, payload pose, battery, armed/mode
"""

from __future__ import annotations

import collections
import contextlib
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from groundstation.mock.control import ControlClient
from groundstation.mock.fleet import MockPorts

if TYPE_CHECKING:
    from groundstation.fleet.config import FleetConfig
    from groundstation.model import PayloadParams

MOCK_COMMAND = (sys.executable, "-m", "groundstation", "mock")


class MockChild:
    """A `groundstation mock …` child process (argv `args`) and its control channel."""

    def __init__(self, args: list[str], ready_timeout_s: float = 20.0) -> None:
        self._args = args
        self._ready_timeout_s = ready_timeout_s
        self._proc: subprocess.Popen | None = None
        self._client: ControlClient | None = None
        self.lines: collections.deque[str] = collections.deque(maxlen=200)
        self.ready: dict = {}

    def start(self) -> MockChild:
        # A session of its own: a Ctrl-C at the owner's terminal is the owner's to handle
        # (SAFETY first); the mock stops when the owner says so, or dies.
        self._proc = subprocess.Popen(
            self._args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        ready = threading.Event()

        def drain() -> None:
            for line in self._proc.stdout:
                self.lines.append(line.rstrip())
                if not ready.is_set() and line.startswith('{"mock": "ready"'):
                    self.ready = json.loads(line)
                    ready.set()
            ready.set()

        threading.Thread(target=drain, daemon=True).start()
        if not ready.wait(self._ready_timeout_s) or not self.ready:
            self.stop()
            raise RuntimeError("mock did not start:\n" + "\n".join(self.lines))
        self._client = ControlClient("127.0.0.1", self.ready["control_port"])
        return self

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def truth(self) -> dict:
        """Ground truth from the mock (see :meth:`MockFleet.truth`)."""
        return self._client.request(cmd="truth")["truth"]

    def inject(self, fault: str) -> None:
        """Arm a fault now, e.g. `"packet-loss:vehicle=2,value=30,duration=5"`."""
        self._client.request(cmd="inject", fault=fault)

    def trigger_state(self, state: str) -> int:
        """Arm the faults declared with `at=STATE+seconds`; returns how many."""
        return int(self._client.request(cmd="trigger_state", state=state)["armed"])

    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def stop(self) -> int | None:
        """Stop the child (control `stop`, then SIGTERM, then SIGKILL); its exit code."""
        if self._proc is None:
            return None
        if self._client is not None:
            with contextlib.suppress(OSError, ConnectionError, RuntimeError):
                self._client.request(cmd="stop")
            self._client.close()
            self._client = None
        deadline = time.monotonic() + 5
        while self._proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(3)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        return self._proc.returncode

    def __exit__(self, *exc) -> None:
        self.stop()


class MockProcess(MockChild):
    """`groundstation mock` in a subprocess, with its control channel.

    `faults` are `KIND:key=value,…` strings; `sysids` overrides 1..N; `payload` is the
    payload's model (default the paper's four-cable one; one cable per vehicle); `extra_args`
    are passed through to the CLI (e.g. `["--physics-rate", "400"]`).
    """

    def __init__(
        self,
        n_vehicles: int = 4,
        ports: MockPorts | None = None,
        faults: list[str] | tuple[str, ...] = (),
        sysids: tuple[int, ...] = (),
        extra_args: list[str] | tuple[str, ...] = (),
        ready_timeout_s: float = 20.0,
        payload: PayloadParams | None = None,
    ):
        self.ports = ports or MockPorts.free(n_vehicles)
        self.n_vehicles = n_vehicles
        self._clock_dir = tempfile.TemporaryDirectory(prefix="groundstation-mock-")
        self.clock_path = Path(self._clock_dir.name) / "clock"  # its simulated time
        args = [
            *MOCK_COMMAND,
            "--vehicles",
            str(n_vehicles),
            "--send-ports",
            ",".join(map(str, self.ports.send_ports)),
            "--listen-ports",
            ",".join(map(str, self.ports.listen_ports)),
            "--payload-port",
            str(self.ports.payload_send_port),
            "--payload-listen-port",
            str(self.ports.payload_listen_port),
            "--status-interval",
            "1",
            "--exit-with-parent",
            "--clock-file",
            str(self.clock_path),
        ]
        if sysids:
            args += ["--sysids", ",".join(map(str, sysids))]
        if payload is not None:
            args += ["--payload-model", json.dumps(payload.to_dict())]
        for f in faults:
            args += ["--fault", f]
        super().__init__([*args, *extra_args], ready_timeout_s)

    @classmethod
    def for_fleet(
        cls, fleet: FleetConfig, faults: list[str] | tuple[str, ...] = (), payload: bool = True
    ) -> MockProcess:
        """The mock standing in for `fleet`: its vehicle count, system IDs and payload model
        (one cable per vehicle; not `payload`: the vehicles alone, as `groundstation
        response` flies one), and the vehicles provisioned with the keys of the links it
        signs."""
        sysids = tuple(v.system_id for v in fleet.vehicles)
        links = [*fleet.vehicles, fleet.payload]
        keys = [
            f"--signing-key={v.system_id}={v.signing.key_path}"
            for v in links
            if v.signing is not None
        ]
        return cls(
            len(fleet.vehicles),
            faults=faults,
            sysids=sysids,
            payload=fleet.model if payload else None,
            extra_args=keys if payload else ["--no-payload", *keys],
        )

    @property
    def sysids(self) -> list[int]:
        return list(self.ready.get("sysids", []))

    def __enter__(self) -> MockProcess:
        self.start()
        return self


VIRTUAL_PAYLOAD_RATE_HZ = 250.0  # its soft cables allow it; the step's cost: DECISIONS 2026-12-21


class VirtualPayloadProcess(MockChild):
    """`groundstation mock --virtual-payload URL…`: the payload and its cables hung from real
    autopilots (read at `vehicle_urls`, pymavlink syntax), its ODOMETRY sent to
    `payload_send_port` (the ground station's payload URL is `udpin://127.0.0.1:PORT`);
    with `vehicle_vision` it is the vehicles' motion capture too. Its physics steps at
    :data:`VIRTUAL_PAYLOAD_RATE_HZ` (its soft cables allow it), so it keeps up beside four
    PX4 instances on two cores."""

    def __init__(
        self,
        vehicle_urls: list[str],
        payload_send_port: int,
        payload_listen_port: int,
        vehicle_vision: bool = False,
        ready_timeout_s: float = 20.0,
    ) -> None:
        self.payload_send_port = payload_send_port
        args = [
            *MOCK_COMMAND,
            "--virtual-payload",
            *vehicle_urls,
            "--payload-port",
            str(payload_send_port),
            "--payload-listen-port",
            str(payload_listen_port),
            "--physics-rate",
            str(VIRTUAL_PAYLOAD_RATE_HZ),
            "--status-interval",
            "1",
            "--exit-with-parent",
            *(["--vehicle-vision"] if vehicle_vision else []),
        ]
        super().__init__(args, ready_timeout_s)

    @property
    def payload_url(self) -> str:
        return f"udpin://127.0.0.1:{self.payload_send_port}"

    def __enter__(self) -> VirtualPayloadProcess:
        self.start()
        return self
