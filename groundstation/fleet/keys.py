"""`groundstation keys new|provision|check FLEET`: the signing keys of the fleet's links.

- `new` makes a key file (0600) for every signed link that has none; existing ones are kept.
- `provision` gives each signed vehicle its key with SETUP_SIGNING, while it is disarmed, over
  the fleet's own port (a vehicle that has a key takes a new one only signed with the old:
  `--signed-with OLD_KEY`); then checks that it signs with the new key.
- `check` listens to each signed link and says whether its vehicle signs with its key,
  another key, or not at all; exit 1 if a link that requires signing is not signed.

Nothing here prints or logs a key. The ports are bound as a flight binds them (exclusively),
so neither runs beside a flight on the same fleet.
"""

from __future__ import annotations

import argparse
import selectors
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from groundstation.flagtypes import number_in
from groundstation.fleet.config import FleetConfig, FleetConfigError, LinkSigning, load_fleet
from groundstation.fleet.errors import FleetError
from groundstation.fleet.guard import bind_exclusive, udpin_address
from groundstation.fleet.signing import (
    FrameSigner,
    SignatureCheck,
    SigningClock,
    SigningError,
    create_key_file,
    load_key,
    timestamp_now,
)

GCS_SYSID, GCS_COMPID = 245, 190  # what SETUP_SIGNING is sent as
PROVISION_SETTLE_S = 0.5  # after SETUP_SIGNING, frames this old are not checked


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "action",
        choices=("new", "provision", "check"),
        help="new: make missing key files; provision: SETUP_SIGNING to each "
        "signed vehicle (disarmed); check: who signs with what",
    )
    parser.add_argument("fleet", help="fleet file, e.g. missions/fleet.toml")
    parser.add_argument(
        "--signed-with",
        type=Path,
        default=None,
        metavar="OLD_KEY",
        help="provision: sign SETUP_SIGNING with this key (a vehicle that has "
        "one takes a new key only so)",
    )
    parser.add_argument(
        "--listen",
        type=number_in(0.2, 60.0, "s"),
        default=2.5,
        help="how long to listen to each link, s (2.5: PX4 sends a HEARTBEAT each second)",
    )


@dataclass
class _Heard:
    """One link's port, listened to: its vehicle's source, armed flag, and the key check."""

    name: str
    signing: LinkSigning
    key: bytes
    sock: object
    source: tuple[str, int] | None = None
    armed: bool = False
    check: SignatureCheck | None = None
    system_ids: set[int] = field(default_factory=set)


def _signed_links(config: FleetConfig) -> list[tuple[str, int, str, LinkSigning]]:
    links = [(v.name, v.system_id, v.url, v.signing) for v in config.vehicles]
    links.append(("payload", config.payload.system_id, config.payload.url, config.payload.signing))
    return [link for link in links if link[3] is not None]


def _new(config: FleetConfig) -> int:
    for name, _, _, signing in _signed_links(config):
        path = signing.key_path
        if path.exists():
            print(f"{name}: key {path} kept")
            continue
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        create_key_file(path)
        print(f"{name}: new key in {path}")
    return 0


def _listen(heard: list[_Heard], listen_s: float) -> None:
    """Read every port for `listen_s`: sources, armed flags, and the key checks."""
    sel = selectors.DefaultSelector()
    for h in heard:
        h.sock.setblocking(False)
        sel.register(h.sock, selectors.EVENT_READ, h)
    deadline = time.monotonic() + listen_s
    try:
        while (left := deadline - time.monotonic()) > 0:
            for key, _ in sel.select(timeout=left):
                _drain(key.data)
    finally:
        sel.close()


def _drain(h: _Heard) -> None:
    while True:
        try:
            data, source = h.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            continue
        h.check.feed(data)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # garbage names no vehicle
            continue
        if any(m.get_type() != "BAD_DATA" for m in msgs):
            h.source = source
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS:
                h.system_ids.add(m.get_srcSystem())
                h.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def _verdict(h: _Heard) -> tuple[bool, str]:
    good, wrong, unsigned = h.check.counts
    if h.source is None:
        return False, f"{h.name}: nothing heard"
    if good and not wrong and not unsigned:
        return True, f"{h.name}: signs with its key ({good} frames checked)"
    if wrong:
        return False, f"{h.name}: signs with another key ({wrong} of {good + wrong + unsigned})"
    return False, f"{h.name}: unsigned ({unsigned} of {good + unsigned} frames checked)"


def _run(args: argparse.Namespace) -> int:
    config = load_fleet(args.fleet)
    links = _signed_links(config)
    if not links:
        print(f"{config.source}: no link is signed (no `signing` table)")
        return 0
    if args.action == "new":
        return _new(config)
    heard: list[_Heard] = []
    try:
        for name, _, url, signing in links:
            address = udpin_address(url)
            if address is None:
                raise FleetError(f"{name} ({url}): signing needs a udpin link")
            key = load_key(signing.key_path)
            sock = bind_exclusive(address, f"{name} ({url})")
            heard.append(_Heard(name, signing, key, sock, check=SignatureCheck(key)))
        _listen(heard, args.listen)
        if args.action == "provision":
            old = load_key(args.signed_with) if args.signed_with is not None else None
            for h in heard:
                _provision(h, old, args.signed_with)
            _listen(heard, PROVISION_SETTLE_S)  # frames sent before the key was taken
            for h in heard:
                h.check = SignatureCheck(h.key)
            _listen(heard, args.listen)
        bad = 0
        for h in heard:
            ok, text = _verdict(h)
            bad += not ok and h.signing.required
            print(text)
        return 1 if bad else 0
    finally:
        for h in heard:
            h.sock.close()


def _provision(h: _Heard, old: bytes | None, old_path: Path | None) -> None:
    if h.source is None or len(h.system_ids) != 1:
        raise FleetError(f"{h.name}: no one vehicle heard ({sorted(h.system_ids)}); nothing sent")
    if h.armed:
        raise FleetError(f"{h.name} is armed: a key is given only to a disarmed vehicle")
    (sysid,) = h.system_ids
    mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    frame = mav.setup_signing_encode(sysid, 1, list(h.key), timestamp_now()).pack(mav)
    if old is not None:
        frame = FrameSigner(old, h.signing.link_id, SigningClock(old_path)).sign(frame)
    h.sock.sendto(frame, h.source)
    print(f"{h.name}: SETUP_SIGNING sent to system {sysid}")


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except (FleetConfigError, FleetError, SigningError) as exc:
        print(f"groundstation keys: {exc}", file=sys.stderr)
        return 2
