"""The mock's control channel: JSON lines over a loopback TCP socket.

Requests (one JSON object a line) and replies (one line each):

- `{"cmd": "truth"}` → `{"ok": true, "truth": {...}}` (see :meth:`MockFleet.truth`);
- `{"cmd": "inject", "fault": "link-loss:vehicle=2,duration=3"}` → `{"ok": true}`;
- `{"cmd": "trigger_state", "state": "HOVER"}` → `{"ok": true, "armed": 1}`;
- `{"cmd": "stop"}` → `{"ok": true}`, then the mock exits.

Errors come back as `{"ok": false, "error": "…"}`; a malformed line never stops the server.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import socketserver
import threading
import time
from collections.abc import Callable

from groundstation.mock.faults import parse_fault
from groundstation.mock.fleet import MockFleet


def handle_request(fleet: MockFleet, request: dict, on_stop: Callable[[], None]) -> dict:
    """Execute one control request against `fleet`."""
    cmd = request.get("cmd")
    if cmd == "truth":
        return {"ok": True, "truth": fleet.truth()}
    if cmd == "inject":
        fleet.inject(parse_fault(str(request.get("fault", ""))))
        return {"ok": True}
    if cmd == "trigger_state":
        return {"ok": True, "armed": fleet.trigger_state(str(request.get("state", "")))}
    if cmd == "stop":
        on_stop()
        return {"ok": True}
    raise ValueError(f"cmd {cmd!r} unknown; allowed truth, inject, trigger_state, stop")


class ControlServer:
    """Serves the control channel for `fleet` on `host:port` (0 = ephemeral) in threads."""

    def __init__(
        self, fleet: MockFleet, on_stop: Callable[[], None], host: str = "127.0.0.1", port: int = 0
    ) -> None:
        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                for raw in self.rfile:
                    try:
                        reply = handle_request(fleet, json.loads(raw), on_stop)
                    except Exception as exc:  # report, keep serving
                        reply = {"ok": False, "error": str(exc)}
                    self.wfile.write((json.dumps(reply) + "\n").encode())

        class Server(socketserver.ThreadingTCPServer):
            daemon_threads = True
            allow_reuse_address = True

        self._server = Server((host, port), Handler)
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def start(self) -> ControlServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()


class ControlClient:
    """Blocking client of the control channel (used by :class:`MockProcess`)."""

    def __init__(self, host: str, port: int, timeout_s: float = 5.0) -> None:
        self._sock = socket.create_connection((host, port), timeout=timeout_s)
        self._file = self._sock.makefile("rwb")
        self._lock = threading.Lock()

    def request(self, **request) -> dict:
        with self._lock:
            self._file.write((json.dumps(request) + "\n").encode())
            self._file.flush()
            line = self._file.readline()
        if not line:
            raise ConnectionError("mock control channel closed")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise RuntimeError(f"mock control: {reply.get('error')}")
        return reply

    def close(self) -> None:
        self._file.close()
        self._sock.close()


def serve_until_stopped(
    stop: threading.Event,
    status_interval_s: float,
    status_line: Callable[[], str],
    parent_pid: int | None = None,
) -> None:
    """Block until `stop` is set (the control channel's `stop`), SIGTERM or Ctrl-C, or, with
    `parent_pid`, until that process is no longer this one's parent (it died: an orphaned
    mock would fly on unseen), printing `status_line()` every `status_interval_s` (never if
    ≤ 0). Call from the main thread."""
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    next_status_s = time.monotonic() + status_interval_s
    try:
        while not stop.wait(min(1.0, status_interval_s) if status_interval_s > 0 else 1.0):
            if parent_pid is not None and os.getppid() != parent_pid:
                with contextlib.suppress(OSError):  # its end of our stdout may be gone too
                    print(f"the parent process {parent_pid} is gone: stopping", flush=True)
                return
            if status_interval_s > 0 and time.monotonic() >= next_status_s:
                next_status_s += status_interval_s
                print(status_line(), flush=True)
    except KeyboardInterrupt:
        pass
