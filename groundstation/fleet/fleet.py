"""The fleet: its vehicles and the payload source through one MAVSDK instance.

:meth:`Fleet.connect` first claims every `udpin` slot's port for this process alone and
listens there for heartbeats and where they come from (:mod:`groundstation.fleet.guard`), so
it can say *which* slot answers with a duplicate or unexpected system ID (MAVSDK would
silently merge two vehicles with one ID into one system) and refuse a system heard from two
sources. It then pins each slot to its vehicle's source, hands all links to one `Mavsdk`
through the guard and waits for every expected system. :meth:`Fleet.snapshot` gathers the
latest telemetry of all of them into one immutable :class:`FleetSnapshot`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor

import mavsdk
import numpy as np

from groundstation.clock import WALL, Clock
from groundstation.fleet.config import FleetConfig, LinkSigning
from groundstation.fleet.errors import FleetError
from groundstation.fleet.frames import FrameError, frame_offsets_ned_m
from groundstation.fleet.guard import Identified, LinkGuard, PortHeldError
from groundstation.fleet.signing import (
    FrameSigner,
    SignatureCheck,
    SigningClock,
    SigningError,
    load_key,
)
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.fleet.vehicle import CommandError, PayloadLink, VehicleLink

__all__ = [
    "Fleet",
    "FleetError",
    "PortHeldError",
    "check_identified",
    "check_ports_free",
    "claim_ports",
]

LOG = logging.getLogger("groundstation.fleet")
MAVSDK_LOG = logging.getLogger("mavsdk")
_MAVSDK_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}
DEFAULT_EXECUTOR_THREADS = 32
LOG_REPEAT_S = 5.0
LOG_REPEAT_MEMORY = 256
COMMAND_THREADS = 16
BATTERY_RATE_HZ = 10.0  # BATTERY_STATUS rate asked of every vehicle, for the energy report


def _slots(config: FleetConfig, payload: bool) -> list[tuple[str, str, bool]]:
    """(name, url, autopilots only) of every link: the vehicles, then the payload."""
    slots = [(v.name, v.url, True) for v in config.vehicles]
    return slots + ([("payload", config.payload.url, False)] if payload else [])


def claim_ports(config: FleetConfig, payload: bool = True) -> LinkGuard:
    """Hold the fleet's `udpin` ports for this process, or PortHeldError naming the holder:
    what a command does first, before it opens or writes anything else."""
    return LinkGuard.claim(_slots(config, payload))


def check_ports_free(config: FleetConfig) -> None:
    """PortHeldError naming the holder if another process holds any of the fleet's ports
    (for a command that checks before it starts anything and connects later)."""
    claim_ports(config).close()


def start_signing(config: FleetConfig, guard: LinkGuard, payload: bool = True) -> None:
    """Sign every link the fleet file asks to (its key loaded now, or FleetError naming
    the slot and the key file); a signed link must be one the guard holds (udpin)."""
    links = [(v.name, v.url, v.signing) for v in config.vehicles]
    if payload:
        links.append(("payload", config.payload.url, config.payload.signing))
    for name, url, signing in links:
        if signing is None:
            continue
        if not guard.guards(name):
            raise FleetError(
                f"{name} ({url}): signing needs a udpin link the ground station "
                "holds; refusing to fly unsigned"
            )
        try:
            key = load_key(signing.key_path)
            clock = SigningClock(signing.key_path)
        except SigningError as exc:
            raise FleetError(f"{name}: {exc}; refusing to fly") from None
        guard.sign(name, FrameSigner(key, signing.link_id, clock), SignatureCheck(key))


def _sources(addresses: tuple[tuple[str, int], ...]) -> str:
    return ", ".join(f"{host}:{port}" for host, port in addresses)


def check_identified(config: FleetConfig, heard: list[Identified]) -> dict[str, tuple]:
    """Refuse duplicate, unexpected or missing system IDs and a system heard from two
    sources, naming the slots (and sources) involved; each slot's vehicle source."""
    expected = {v.name: v.system_id for v in config.vehicles}
    expected["payload"] = config.payload.system_id
    owners: dict[int, list[str]] = {}
    for h in heard:
        for sid in h.system_ids:
            owners.setdefault(sid, []).append(h.name)
    for sid, names in owners.items():
        if len(names) > 1:
            raise FleetError(
                f"system ID {sid} answers on {len(names)} slots ({', '.join(names)})"
                f": every vehicle needs its own MAV_SYS_ID; refusing to fly"
            )
    pinned = {}
    for h in heard:
        want = expected[h.name]
        if not h.system_ids:
            raise FleetError(f"{h.name} ({h.url}): no heartbeat heard; expected system {want}")
        if h.system_ids != (want,):
            raise FleetError(
                f"{h.name} ({h.url}): answers as system "
                f"{', '.join(map(str, h.system_ids))}, expected {want}"
                f" (from {_sources(tuple(a for s in h.senders.values() for a in s))})"
            )
        if len(sources := h.senders[want]) > 1:
            raise FleetError(
                f"{h.name} ({h.url}): system {want} heard from {len(sources)} sources "
                f"({_sources(sources)}): a forged sender, or a second simulator or link for "
                "this vehicle; refusing to fly"
            )
        pinned[h.name] = sources[0]
    return pinned


class MavsdkLogRouter:
    """MAVSDK's C++ log into the `mavsdk` logger; a line that repeats (a dead vehicle gives
    "Sending message failed" at the setpoint rate) is passed once per `repeat_s`, with the
    count of the ones held back."""

    def __init__(self, repeat_s: float = LOG_REPEAT_S) -> None:
        self.repeat_s = repeat_s
        self._last: dict[str, tuple[float, int]] = {}  # message → (time passed, held back)

    def __call__(self, level, message: str, _file, _line) -> bool:
        now = time.monotonic()
        passed_s, held = self._last.get(message, (-math.inf, 0))
        if now - passed_s < self.repeat_s:
            self._last[message] = (passed_s, held + 1)
            return True
        if len(self._last) > LOG_REPEAT_MEMORY:
            self._last.clear()
        self._last[message] = (now, 0)
        more = f" (and {held} more in {now - passed_s:.0f} s)" if held else ""
        MAVSDK_LOG.log(_MAVSDK_LEVELS.get(int(level), logging.INFO), "%s%s", message, more)
        return True


async def _systems(
    sdk: mavsdk.Mavsdk, config: FleetConfig, guard: LinkGuard, payload: bool, timeout_s: float
) -> dict[int, mavsdk.System]:
    """Every link handed to `sdk` (through the guard where it holds the slot) and every
    expected system found within `timeout_s`, by system ID; FleetError naming what is not."""
    loop = asyncio.get_running_loop()
    for name, url, _ in _slots(config, payload):
        link_url = guard.mavsdk_url(name) if guard.guards(name) else url
        try:
            await loop.run_in_executor(None, sdk.add_any_connection_with_handle, link_url)
        except ConnectionError as exc:  # MAVSDK's: the URL could not be opened
            raise FleetError(f"{name}: {link_url}: {exc}; refusing to fly") from exc
    wanted = {v.system_id for v in config.vehicles}
    wanted |= {config.payload.system_id} if payload else set()
    deadline = time.monotonic() + timeout_s
    while True:
        found = await loop.run_in_executor(None, sdk.get_systems)
        systems = {s.get_system_id(): s for s in found}
        if wanted <= set(systems) or time.monotonic() > deadline:
            break
        await asyncio.sleep(0.1)
    if missing := sorted(wanted - set(systems)):
        names = [v.name for v in config.vehicles if v.system_id in missing]
        names += ["payload"] if config.payload.system_id in missing else []
        raise FleetError(
            f"no MAVLink system {missing} ({', '.join(names)}) within "
            f"{timeout_s:g} s; refusing to fly"
        )
    return {sid: systems[sid] for sid in sorted(wanted)}


async def _place_frames(
    config: FleetConfig, vehicles: list[VehicleLink], payload: PayloadLink
) -> None:
    """Each vehicle's frame offset from the GPS origins (and, for `ground` heights, the
    grounded heights) its links report; FleetError if the frames do not agree."""
    origins = await asyncio.gather(*(v.gps_origin() for v in vehicles), payload.gps_origin())
    grounded = None
    if config.frames.heights == "ground":
        grounded = await asyncio.gather(*(v.grounded_down_m() for v in vehicles))
    try:
        offsets = frame_offsets_ned_m(config, list(origins[:-1]), origins[-1], grounded)
    except FrameError as exc:
        raise FleetError(f"{exc}; refusing to fly") from exc
    for vehicle, offset in zip(vehicles, offsets, strict=True):
        vehicle.set_frame_offset(offset)


class Fleet:
    """Connected vehicles in cable order plus the payload link; see :meth:`connect`."""

    def __init__(
        self,
        config: FleetConfig,
        sdk: mavsdk.Mavsdk,
        vehicles: tuple[VehicleLink, ...],
        payload: PayloadLink | None,
        pool: ThreadPoolExecutor,
        guard: LinkGuard,
        clock: Clock = WALL,
    ) -> None:
        self.config = config
        self.clock = clock  # the flight's clock: receive times, snapshots
        self.vehicles = vehicles
        self.payload = payload  # None: connected for parameters only
        self._sdk = sdk
        self._pool = pool
        self._guard = guard

    @classmethod
    async def connect(
        cls,
        config: FleetConfig,
        timeout_s: float = 10.0,
        probe_s: float = 2.5,
        payload: bool = True,
        guard: LinkGuard | None = None,
        clock: Clock = WALL,
    ) -> Fleet:
        """Claim the ports (or take the `guard` already holding them), identify and pin each
        slot's vehicle, connect all through one Mavsdk, wait for every expected system, and
        reconcile their frames; `clock` times what they hear (:mod:`groundstation.clock`).
        `payload=False` connects the vehicles only (parameters need
        no payload estimate); such a fleet has no snapshots. On any failure nothing stays
        open: MAVSDK, its plugins and the command pool are closed, every port released."""
        guard = guard if guard is not None else claim_ports(config, payload)
        try:
            return await cls._connect(config, guard, timeout_s, probe_s, payload, clock)
        except BaseException:
            guard.close()
            raise

    @classmethod
    async def _connect(
        cls,
        config: FleetConfig,
        guard: LinkGuard,
        timeout_s: float,
        probe_s: float,
        payload: bool,
        clock: Clock,
    ) -> Fleet:
        loop = asyncio.get_running_loop()
        # MAVSDK's asyncio wrappers use the loop's default pool (6 threads on 2 cores);
        # their waits must never queue behind each other or behind the control path.
        loop.set_default_executor(ThreadPoolExecutor(DEFAULT_EXECUTOR_THREADS, "mavsdk"))
        mavsdk.log_subscribe(MavsdkLogRouter())
        start_signing(config, guard, payload)
        pinned = check_identified(config, await guard.identify(probe_s))
        for name, source in pinned.items():
            guard.pin(name, source)
        # MAVSDK's own (synchronous) classes, whose blocking calls go to the pool: the
        # vehicle links run its synchronous plugins on the systems it returns
        with contextlib.ExitStack() as opened:  # all of it undone on any failure
            ground_station = mavsdk.ComponentType.GROUND_STATION
            sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(ground_station))
            opened.callback(sdk.destroy)
            systems = await _systems(sdk, config, guard, payload, timeout_s)
            pool = ThreadPoolExecutor(COMMAND_THREADS, "fleet-cmd")
            opened.callback(pool.shutdown, wait=False, cancel_futures=True)
            vehicles = []
            for v in config.vehicles:
                vehicles.append(VehicleLink(v, systems[v.system_id], pool, clock))
                opened.callback(vehicles[-1].close)
            payload_link = None
            if payload:
                payload_link = PayloadLink(
                    config.payload, systems[config.payload.system_id], pool, clock
                )
                opened.callback(payload_link.close)
                await _place_frames(config, vehicles, payload_link)
            LOG.info("fleet connected: systems %s", sorted(systems))
            results = await asyncio.gather(
                *(v.request_battery_rate(BATTERY_RATE_HZ) for v in vehicles),
                return_exceptions=True,
            )
            for result in results:
                if isinstance(result, CommandError):  # the report then works from PX4's default
                    LOG.warning("%s", result)
                elif isinstance(result, BaseException):
                    raise result
            opened.pop_all()
        return cls(config, sdk, tuple(vehicles), payload_link, pool, guard, clock)

    def signatures(self) -> dict[str, tuple[LinkSigning, tuple[int, int, int]]]:
        """Each signed link's signing and what its vehicle's frames showed so far: (signed
        with the key, signed otherwise, unsigned) counts of the frames checked."""
        links = [(v.name, v.signing) for v in self.config.vehicles]
        if self.payload is not None:
            links.append(("payload", self.config.payload.signing))
        return {
            name: (signing, self._guard.signature_counts(name) or (0, 0, 0))
            for name, signing in links
            if signing is not None
        }

    def frame_offsets_ned_m(self) -> np.ndarray:
        """Where each vehicle's local origin lies in the fleet's frame, (n, 3) NED m."""
        return np.array([v.frame_offset_ned_m for v in self.vehicles])

    def snapshot(self, now_s: float | None = None) -> FleetSnapshot:
        now = self.clock.now_s() if now_s is None else now_s
        timeout = self.config.limits.link_timeout_s
        return FleetSnapshot(
            t_mono_s=now,
            t_utc_ns=self.clock.utc_ns(now),
            vehicles=tuple(v.telemetry(now, timeout) for v in self.vehicles),
            payload=self.payload.estimate(now),
            foreign_sources=self._guard.foreign_sources(),
        )

    async def wait_for_telemetry(self, timeout_s: float = 5.0) -> FleetSnapshot:
        """Wait until every vehicle has reported position, mode and battery, and the payload
        an estimate (or the timeout passes; preflight then names what is missing)."""
        deadline = self.clock.now_s() + timeout_s
        while True:
            snap = self.snapshot()
            ready = all(
                v.position_age_s < 1.0
                and v.flight_mode != "UNKNOWN"
                and v.battery_remaining_frac == v.battery_remaining_frac  # not NaN
                for v in snap.vehicles
            )
            if (ready and snap.payload.age_s < 1.0) or snap.t_mono_s > deadline:
                return snap
            await self.clock.sleep(0.05)

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
        if self.payload is not None:
            self.payload.close()
        self._sdk.destroy()
        self._guard.close()
        self._pool.shutdown(wait=False, cancel_futures=True)
