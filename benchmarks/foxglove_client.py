"""A Foxglove WebSocket client that subscribes to every channel the server advertises and
keeps every message it receives, on its own thread (the foxglove.websocket.v1 protocol,
which the foxglove-sdk's server names `foxglove.sdk.v1`)."""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"  # the foxglove-sdk server's name of foxglove.websocket.v1
MESSAGE_DATA = 0x01  # binary opcode: u32 subscription id, u64 log time (ns), payload


@dataclass(frozen=True)
class Received:
    topic: str
    log_time_ns: int
    data: bytes


class LiveClient:
    """Connects to `url` (retrying until `connect_timeout_s`), subscribes to each channel as
    it is advertised, and collects messages until the server closes or :meth:`stop`."""

    def __init__(self, url: str, connect_timeout_s: float = 20.0) -> None:
        self.url = url
        self.channels: dict[int, dict] = {}  # channel id → the advertised channel
        self.messages: list[Received] = []
        self.error: BaseException | None = None
        self.connected = threading.Event()
        self._timeout_s = connect_timeout_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-client", daemon=True)
        self._thread.start()

    def topics(self) -> dict[str, int]:
        """Messages received per topic."""
        out: dict[str, int] = {}
        for m in self.messages:
            out[m.topic] = out.get(m.topic, 0) + 1
        return out

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)

    def _run(self) -> None:
        deadline = time.monotonic() + self._timeout_s
        try:
            while True:
                try:
                    ws = connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=2)
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            with ws:
                self.connected.set()
                self._receive(ws)
        except BaseException as exc:  # reported to the test through .error
            self.error = exc

    def _receive(self, ws) -> None:
        subscriptions: dict[int, str] = {}  # subscription id → topic
        while not self._stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        self.channels[ch["id"]] = ch
                        sub_id = len(subscriptions) + 1
                        subscriptions[sub_id] = ch["topic"]
                        subs.append({"id": sub_id, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.append(Received(subscriptions[sub_id], log_time, bytes(frame[13:])))
