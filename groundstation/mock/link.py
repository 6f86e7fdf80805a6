"""One UDP MAVLink 2 endpoint of the mock, with injectable link faults.

A :class:`MavlinkLink` binds one loopback port (the vehicle's "listen" port), sends to one
fixed peer (the ground station's port, PX4 SITL style) and to every other client it has
heard a valid MAVLink message from in the last :data:`PEER_TIMEOUT_S` (so pymavlink can
listen in as a second client by sending to the listen port). Each datagram is parsed on its
own with a fresh parser, so garbage in one datagram can never corrupt, stall or crash the
next one. Like a PX4 link started with forwarding (`mavlink start -f`: its GCS and API links),
it passes on what one client sends that is not for this vehicle (broadcast, or addressed to
another system) to its other clients. Faults (:class:`LinkCondition`): link down (both
directions), random packet loss (%, both directions) and added one-way latency (ms, both
directions).

Signing, as PX4 does it (`docs/en/mavlink/message_signing.md`): with a key set
(:meth:`MavlinkLink.set_signing_key`), every frame sent is signed, and a received frame is
taken only if pymavlink's own check passes (the key, and a timestamp newer than the last on
its stream), or if it is one of the few PX4 takes unsigned (HEARTBEAT, RADIO_STATUS,
ADSB_VEHICLE, COLLISION). The others are dropped and counted (`rx_refused`).
"""

from __future__ import annotations

import contextlib
import fcntl
import heapq
import logging
import os
import random
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.fleet.signing import timestamp_now

LOG = logging.getLogger(__name__)

PEER_TIMEOUT_S = 10.0
MAX_PEERS = 8
MAX_DATAGRAMS_PER_POLL = 512


@dataclass(frozen=True)
class LinkCondition:
    """Faults applied to a link: `down` drops everything, loss in %, latency in ms."""

    down: bool = False
    loss_pct: float = 0.0
    latency_ms: float = 0.0


@dataclass(frozen=True)
class LinkStats:
    """Counters since the link opened."""

    rx_datagrams: int
    rx_messages: int
    rx_bad: int
    tx_messages: int
    dropped: int
    rx_refused: int = 0  # frames refused by signing (unsigned, another key, replayed)


class MessageLink(Protocol):
    """What a mock system needs of its link, whatever carries it (UDP here, in-process in
    :mod:`groundstation.simtime`): messages in and out at the caller's time, and faults."""

    condition: LinkCondition

    def receive(self, now_s: float) -> list[mavlink.MAVLink_message]: ...

    def send(self, msg: mavlink.MAVLink_message, now_s: float) -> None: ...

    def flush(self, now_s: float) -> None: ...

    def close(self) -> None: ...


class MavlinkLink:
    """UDP endpoint: `receive(now_s)` → parsed messages, `send(msg, now_s)`.

    `sysid`/`compid` are the MAVLink source of everything sent. Time is the caller's
    monotonic clock in seconds; latency is realised by :meth:`receive` and :meth:`flush`.
    """

    def __init__(
        self,
        sysid: int,
        compid: int,
        listen_port: int,
        send_port: int,
        host: str = "127.0.0.1",
        seed: int | None = None,
        forwarding: bool = False,
    ) -> None:
        self.sysid = sysid
        self.forwarding = forwarding
        self.listen_port = listen_port
        self.target = (host, send_port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind((host, listen_port))
        self._sock.setblocking(False)
        self._encoder = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = self._encoder.signing  # shared by every datagram's parser
        self._rng = random.Random(seed if seed is not None else sysid)
        self._peers: dict[tuple[str, int], float] = {}
        self._rx_delayed: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._tx_delayed: list[tuple[float, int, bytes]] = []
        self._counter = 0
        self.condition = LinkCondition()
        self._rx_datagrams = self._rx_messages = self._rx_bad = 0
        self._tx_messages = self._dropped = 0

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def stats(self) -> LinkStats:
        return LinkStats(
            self._rx_datagrams,
            self._rx_messages,
            self._rx_bad,
            self._tx_messages,
            self._dropped,
            self.signing.reject_count,
        )

    @property
    def signing_key(self) -> bytes | None:
        return self.signing.secret_key

    def set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Sign and check with `key` from now on (None: neither); timestamps start no
        earlier than `initial_timestamp` (nor the clock)."""
        s = self.signing
        s.secret_key = key
        s.sign_outgoing = key is not None
        s.allow_unsigned_callback = _px4_unsigned if key is not None else None
        s.timestamp = max(s.timestamp, initial_timestamp, timestamp_now())
        s.stream_timestamps.clear()

    def peers(self, now_s: float) -> list[tuple[str, int]]:
        """Addresses telemetry goes to: the fixed target plus recently heard clients."""
        live = [a for a, t in self._peers.items() if now_s - t < PEER_TIMEOUT_S]
        return [self.target, *(a for a in live if a != self.target)]

    def _lost(self) -> bool:
        c = self.condition
        if c.down or (c.loss_pct > 0 and self._rng.random() * 100.0 < c.loss_pct):
            self._dropped += 1
            return True
        return False

    def receive(self, now_s: float) -> list[mavlink.MAVLink_message]:
        """Read every pending datagram; return the valid messages due by `now_s`."""
        out: list[mavlink.MAVLink_message] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier send
                continue
            self._rx_datagrams += 1
            if self._lost():
                continue
            if self.condition.latency_ms > 0:
                self._counter += 1
                due = now_s + self.condition.latency_ms / 1000.0
                heapq.heappush(self._rx_delayed, (due, self._counter, data, addr))
            else:
                out.extend(self._parse(data, addr, now_s))
        while self._rx_delayed and self._rx_delayed[0][0] <= now_s:
            _, _, data, addr = heapq.heappop(self._rx_delayed)
            out.extend(self._parse(data, addr, now_s))
        return out

    def _parse(
        self, data: bytes, addr: tuple[str, int], now_s: float
    ) -> list[mavlink.MAVLink_message]:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        parser.signing = self.signing
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises assorted errors on hostile input
            self._rx_bad += 1
            return []
        good = [
            m
            for m in msgs
            if m.get_type() not in ("BAD_DATA", "UNKNOWN")
            and not m.get_type().startswith("UNKNOWN")
        ]
        self._rx_bad += len(msgs) - len(good)
        if good:
            if addr in self._peers or len(self._peers) < MAX_PEERS:
                self._peers[addr] = now_s
            self._rx_messages += len(good)
            if self.forwarding:
                self._forward(good, addr, now_s)
        return good

    def _forward(self, msgs: list, source: tuple[str, int], now_s: float) -> None:
        """Pass on to the other clients what is not for this vehicle alone."""
        others = [a for a in self.peers(now_s) if a != source]
        for m in msgs:
            if m.get_srcSystem() == self.sysid or getattr(m, "target_system", 0) == self.sysid:
                continue
            for addr in others:
                with contextlib.suppress(OSError):
                    self._sock.sendto(m.get_msgbuf(), addr)

    def send(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Pack and send to every peer (or queue it when latency is injected)."""
        data = msg.pack(self._encoder)
        self._tx_messages += 1
        if self._lost():
            return
        if self.condition.latency_ms > 0:
            self._counter += 1
            due = now_s + self.condition.latency_ms / 1000.0
            heapq.heappush(self._tx_delayed, (due, self._counter, data))
            return
        self._sendto_peers(data, now_s)

    def flush(self, now_s: float) -> None:
        """Send the delayed outgoing datagrams whose time has come."""
        while self._tx_delayed and self._tx_delayed[0][0] <= now_s:
            _, _, data = heapq.heappop(self._tx_delayed)
            self._sendto_peers(data, now_s)

    def _sendto_peers(self, data: bytes, now_s: float) -> None:
        for addr in self.peers(now_s):
            with contextlib.suppress(OSError):  # nobody listening, buffer full: UDP drops
                self._sock.sendto(data, addr)

    def close(self) -> None:
        self._sock.close()


def _px4_unsigned(_mav, msg_id: int) -> bool:
    """What PX4 takes unsigned once a key is set."""
    return msg_id in px4.UNSIGNED_ACCEPTED


#: Where free ports are drawn from: below Linux's default ephemeral range (32768–60999), so a
#: port chosen here is never handed out meanwhile to another process's port-0 bind or unbound
#: send (a probe that bound port 0 got ports the kernel was free to give a parallel test's
#: probe before the first was used: "port held by another process (released since)").
FREE_PORT_RANGE = (20000, 32768)


def udp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether UDP `port` on `host` can be bound right now (without address reuse; released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


#: How long a port drawn by :func:`free_udp_ports` stays promised to its caller: no other
#: caller on this machine is given it meanwhile, though nothing may hold it bound yet (a
#: mock's ground-station ports stay unbound until the ground station connects, seconds later).
PORT_PROMISE_S = 600.0


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """`count` distinct UDP ports free right now (:func:`udp_port_free`), drawn at random from
    :data:`FREE_PORT_RANGE`, none promised to another caller in the last
    :data:`PORT_PROMISE_S` (the promises are files in this user's directory of promises,
    drawn under one lock, so two mocks starting together never share a port). Where the
    directory cannot be written, the ports are drawn unpromised, with a warning."""
    promises = Path(tempfile.gettempdir()) / f"groundstation-udp-ports-{os.getuid()}"
    try:
        promises.mkdir(mode=0o700, exist_ok=True)
        with open(promises / "lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            return _draw_ports(count, host, promises)
    except OSError as exc:
        if isinstance(exc, NoFreePortsError):
            raise
        LOG.warning("port promises in %s unavailable (%s): drawing unpromised", promises, exc)
        return _draw_ports(count, host, None)


class NoFreePortsError(OSError):
    """Not enough free UDP ports in :data:`FREE_PORT_RANGE`."""


def _draw_ports(count: int, host: str, promises: Path | None) -> list[int]:
    lo, hi = FREE_PORT_RANGE
    now_s = time.time()
    ports: list[int] = []
    for port in random.SystemRandom().sample(range(lo, hi), min(hi - lo, 50 * count)):
        promise = None if promises is None else promises / str(port)
        if promise is not None and _promised_since(promise) > now_s - PORT_PROMISE_S:
            continue
        if not udp_port_free(port, host):
            continue
        if promise is not None:
            promise.touch()
        ports.append(port)
        if len(ports) == count:
            return ports
    raise NoFreePortsError(f"no {count} free UDP ports on {host} in {lo}–{hi - 1}")


def _promised_since(promise: Path) -> float:
    """When the port was last promised (epoch s; -inf: never)."""
    try:
        return promise.stat().st_mtime
    except FileNotFoundError:
        return float("-inf")
