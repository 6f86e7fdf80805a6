"""The fleet's UDP links, held exclusively, with one source per vehicle.

Every `udpin` slot's port is bound here without address reuse, so while a flight holds it
the kernel refuses the port to any other socket: a second ground-station command, or any
other program. (MAVSDK binds its own `udpin` sockets with SO_REUSEADDR, and Linux hands a
unicast datagram to the newest of the sockets sharing a port: a second MAVSDK on the port
takes the links away.) MAVSDK talks to each slot through a loopback port of the guard's
(`udpout://127.0.0.1:P`), and the guard passes datagrams between the two untouched.

While the fleet identifies its vehicles (:meth:`LinkGuard.identify`) the guard reads each
port's HEARTBEATs and where they come from; the fleet then pins each slot to the one source
of its vehicle (:meth:`LinkGuard.pin`). From then on only that source's datagrams reach
MAVSDK: another sender's are dropped, and kept as a :class:`ForeignSource` (where from, which
systems it claims to be, how many) for the preflight and the runner to raise.

On a signed link (:meth:`LinkGuard.sign`) every frame MAVSDK sends is signed on its way out
(MAVSDK cannot sign), keeping its system ID, component ID and sequence; the vehicle's frames
pass untouched, and a sample of them (a few per second) is checked against the key, for the
preflight to say whether the vehicle signs with it (:meth:`LinkGuard.signature_counts`).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.fleet.errors import FleetError
from groundstation.fleet.holders import describe_udp_holders
from groundstation.fleet.signing import FrameSigner, SignatureCheck
from groundstation.fleet.snapshot import Address, ForeignSource

LOG = logging.getLogger("groundstation.fleet")
IDENTIFY_DWELL_S = 1.2  # after a port's first heartbeat, listen this long for a second sender
FOREIGN_PARSE_INTERVAL_S = 0.2  # a foreign sender's datagrams are parsed at most this often
MAX_DATAGRAM_BYTES = 65535
MAX_DATAGRAMS_PER_WAKE = 256
RECEIVE_BUFFER_BYTES = 1 << 20
SIGNATURE_CHECK_INTERVAL_S = 0.1  # a signed vehicle's datagrams are checked at most this often


class PortHeldError(FleetError):
    """A fleet port is bound by another socket; the message names the slot and the holder."""


def udpin_address(url: str) -> Address | None:
    """(host, port) a listening UDP URL binds (`udpin://HOST:PORT`, or `udp://` to an empty
    or zero host, as MAVSDK reads it); None for any other kind of link."""
    scheme, _, rest = url.partition("://")
    host, _, port = rest.rpartition(":")
    if scheme == "udpin" or (scheme == "udp" and host in ("", "0.0.0.0")):
        return (host or "0.0.0.0", int(port))
    return None


def bind_exclusive(address: Address, what: str) -> socket.socket:
    """A UDP socket bound to `address` without address reuse, or PortHeldError naming who
    holds the port (`what` says whose port it is)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        if exc.errno != errno.EADDRINUSE:
            raise FleetError(f"{what}: cannot listen on {address[0]}:{address[1]}: {exc}") from exc
        raise PortHeldError(
            f"{what}: UDP port {address[1]} is held by {describe_udp_holders(address[1])}; "
            "refusing to open it (another command is using this fleet)"
        ) from None
    return sock


def heartbeat_senders(data: bytes, autopilots_only: bool) -> set[int]:
    """System IDs of the HEARTBEATs in one datagram: autopilots only (a vehicle's slot), or
    any sender but a ground station (the payload's): a PX4 link forwards what it hears
    (:func:`groundstation.px4.heartbeat_is_vehicle`)."""
    ids = set()
    for msg in _parse(data):
        if msg.get_type() != "HEARTBEAT" or msg.type == mavlink.MAV_TYPE_GCS:
            continue
        if not autopilots_only or px4.heartbeat_is_vehicle(msg.type, msg.autopilot):
            ids.add(msg.get_srcSystem())
    return ids


def _parse(data: bytes) -> list:
    """The MAVLink messages in one datagram, each datagram with a parser of its own."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        return [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    except Exception:  # a garbled datagram names no sender; it is still counted
        return []


@dataclass(frozen=True)
class Identified:
    """What one port heard while identifying: HEARTBEAT senders' system IDs, each with the
    sources (host, port) it came from."""

    name: str
    url: str
    senders: dict[int, tuple[Address, ...]]

    @property
    def system_ids(self) -> tuple[int, ...]:
        return tuple(sorted(self.senders))


@dataclass
class _Foreign:
    system_ids: set[int]
    datagrams: int
    first_s: float
    last_s: float
    parsed_s: float


@dataclass
class _Slot:
    """One guarded port: the fleet side (`outer`), MAVSDK's side (`inner`), who is who."""

    name: str
    url: str
    autopilots_only: bool
    outer: socket.socket
    inner: socket.socket
    first_heard_s: float | None = None
    heard: dict[int, set[Address]] = field(default_factory=dict)  # while identifying
    pinned: Address | None = None  # the vehicle's own source, once identified
    mavsdk: Address | None = None  # MAVSDK's udpout socket, learnt from its first datagram
    foreign: dict[Address, _Foreign] = field(default_factory=dict)
    signer: FrameSigner | None = None  # signs what MAVSDK sends (a signed link)
    check: SignatureCheck | None = None  # … and checks a sample of what the vehicle sends
    checked_s: float = -float("inf")


class LinkGuard:
    """Holds the fleet's `udpin` ports from :meth:`claim` until :meth:`close`."""

    def __init__(self, slots: list[_Slot]) -> None:
        self._slots = {s.name: s for s in slots}
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._thread = threading.Thread(target=self._serve, name="link-guard", daemon=True)
        self._thread.start()

    @classmethod
    def claim(cls, slots: list[tuple[str, str, bool]]) -> LinkGuard:
        """Bind every `udpin` slot of (name, url, autopilots only) exclusively, or raise
        PortHeldError naming the first held one (nothing stays bound then)."""
        taken: list[_Slot] = []
        try:
            for name, url, autopilots_only in slots:
                address = udpin_address(url)
                if address is None:
                    continue
                outer = bind_exclusive(address, f"{name} ({url})")
                inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                taken.append(_Slot(name, url, autopilots_only, outer, inner))
                inner.bind(("127.0.0.1", 0))
                for sock in (outer, inner):
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
                    sock.setblocking(False)
        except BaseException:
            for slot in taken:
                slot.outer.close()
                slot.inner.close()
            raise
        return cls(taken)

    def guards(self, name: str) -> bool:
        return name in self._slots

    def mavsdk_url(self, name: str) -> str:
        """The URL MAVSDK connects to for slot `name` (the guard's loopback port)."""
        return f"udpout://127.0.0.1:{self._slots[name].inner.getsockname()[1]}"

    async def identify(self, timeout_s: float) -> list[Identified]:
        """Listen until every port has heard a heartbeat and `IDENTIFY_DWELL_S` more (so a
        second sender shows too), or `timeout_s`; what each port heard."""
        deadline = time.monotonic() + timeout_s
        while (now := time.monotonic()) < deadline:
            with self._lock:
                firsts = [s.first_heard_s for s in self._slots.values()]
            if not firsts:  # no port of its own: nothing to identify
                break
            if all(f is not None for f in firsts) and now >= max(firsts) + IDENTIFY_DWELL_S:
                break
            await asyncio.sleep(0.05)
        with self._lock:
            return [
                Identified(s.name, s.url, {k: tuple(sorted(v)) for k, v in s.heard.items()})
                for s in self._slots.values()
            ]

    def sign(self, name: str, signer: FrameSigner, check: SignatureCheck) -> None:
        """Sign what MAVSDK sends on slot `name` from now on, and check its vehicle's."""
        with self._lock:
            slot = self._slots[name]
            slot.signer, slot.check = signer, check

    def signature_counts(self, name: str) -> tuple[int, int, int] | None:
        """(good signatures, bad ones, unsigned frames) of the vehicle's frames checked on
        slot `name`; None for a link that is not signed."""
        with self._lock:
            check = self._slots[name].check
            return check.counts if check is not None else None

    def pin(self, name: str, source: Address) -> None:
        """Slot `name`'s vehicle speaks from `source`: pass its datagrams, drop others'."""
        with self._lock:
            self._slots[name].pinned = source

    def foreign_sources(self) -> tuple[ForeignSource, ...]:
        """Every sender other than its slot's vehicle heard since the slots were pinned."""
        with self._lock:
            return tuple(
                ForeignSource(
                    s.name,
                    s.url,
                    addr,
                    tuple(sorted(f.system_ids)),
                    f.datagrams,
                    f.first_s,
                    f.last_s,
                    s.pinned,
                )
                for s in self._slots.values()
                for addr, f in s.foreign.items()
            )

    def close(self) -> None:
        """Stop forwarding and release every port."""
        if self._closing.is_set():
            return
        self._closing.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        self._thread.join(timeout=2.0)
        for slot in self._slots.values():
            slot.outer.close()
            slot.inner.close()
        self._wake_r.close()
        self._wake_w.close()

    # ------------------------------------------------------------ the forwarding thread

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        for slot in self._slots.values():
            sel.register(slot.outer, selectors.EVENT_READ, (slot, True))
            sel.register(slot.inner, selectors.EVENT_READ, (slot, False))
        try:
            while not self._closing.is_set():
                for key, _ in sel.select(timeout=0.5):
                    if key.data is None:
                        continue
                    slot, from_fleet = key.data
                    self._drain(slot, from_fleet)
        except Exception:  # every link goes silent: the runner's link monitors take over
            LOG.exception("link guard stopped forwarding")
        finally:
            sel.close()

    def _drain(self, slot: _Slot, from_fleet: bool) -> None:
        sock = slot.outer if from_fleet else slot.inner
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                data, source = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP error from an earlier send: nothing to read
                continue
            with contextlib.suppress(OSError):  # a full buffer or a vanished peer: dropped
                if from_fleet:
                    self._from_fleet(slot, data, source)
                else:
                    self._from_mavsdk(slot, data, source)

    def _from_fleet(self, slot: _Slot, data: bytes, source: Address) -> None:
        if source == slot.pinned:
            if slot.mavsdk is not None:
                slot.inner.sendto(data, slot.mavsdk)
            if slot.check is not None:
                now = time.monotonic()
                if now - slot.checked_s >= SIGNATURE_CHECK_INTERVAL_S:
                    slot.checked_s = now
                    with self._lock:
                        slot.check.feed(data)
            return
        now = time.monotonic()
        with self._lock:
            if slot.pinned is None:  # identifying: who sends heartbeats from where
                for sid in heartbeat_senders(data, slot.autopilots_only):
                    slot.heard.setdefault(sid, set()).add(source)
                    if slot.first_heard_s is None:
                        slot.first_heard_s = now
                return
            seen = slot.foreign.get(source)
            if seen is None:
                seen = slot.foreign[source] = _Foreign(set(), 0, now, now, -float("inf"))
            seen.datagrams += 1
            seen.last_s = now
            if now - seen.parsed_s >= FOREIGN_PARSE_INTERVAL_S:  # a flood costs little
                seen.parsed_s = now
                seen.system_ids |= {m.get_srcSystem() for m in _parse(data)}

    def _from_mavsdk(self, slot: _Slot, data: bytes, source: Address) -> None:
        if slot.mavsdk is None and source[0] == "127.0.0.1":
            slot.mavsdk = source
        if source == slot.mavsdk and slot.pinned is not None:
            if slot.signer is not None:
                data = slot.signer.sign(data)
            slot.outer.sendto(data, slot.pinned)
