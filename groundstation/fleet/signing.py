"""MAVLink 2 message signing on the fleet's links: key files, the signing timestamp, the
signer of the ground station's frames and the check of a vehicle's.

A link's key is 32 bytes in a file of its own (created 0600, refused if others may read it;
never logged or printed). As QGroundControl and MAVProxy do, a key may also come from a
passphrase (its SHA-256). A signed frame carries a link ID, a 48-bit timestamp (10 µs units
since 2015-01-01 UTC) and 6 bytes of SHA-256 over the key and the frame; a receiver refuses
a timestamp not newer than the last it took on that stream. So the timestamps a key signs
with must only grow, across restarts too: each key file has a `.timestamp` file beside it
with the last timestamp signed (:class:`SigningClock`).

Signing and checking are pymavlink's own (`MAVLink.signing`); this module holds the state
they need and the frames they work on, one datagram at a time.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

KEY_BYTES = 32
MAVLINK_EPOCH_UTC_S = 1420070400  # 2015-01-01T00:00:00Z
TICKS_PER_S = 100_000  # the signing timestamp counts 10 µs
TIMESTAMP_SAVE_TICKS = 60 * TICKS_PER_S  # the `.timestamp` file is kept this far ahead
_HEADER_BYTES = 10  # MAVLink 2: magic, length, flags ×2, sequence, system, component, ID ×3
_CRC_BYTES = 2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


class SigningError(ValueError):
    """A key that cannot be used; the message names the file and what is wrong."""


def create_key_file(path: Path) -> bytes:
    """A new random key in a new file (0600); refuses to overwrite one."""
    path = Path(path)
    key = secrets.token_bytes(KEY_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningError(f"{path}: a key file is already there; not overwritten") from None
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    return key


def key_from_passphrase(passphrase: str) -> bytes:
    """The key QGroundControl and MAVProxy derive from a passphrase (its SHA-256)."""
    if not passphrase:
        raise SigningError("an empty passphrase makes no key")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: Path) -> bytes:
    """The key in `path`: exactly 32 bytes, readable by its owner only."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        data = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        why = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise SigningError(f"{path}: cannot read the key file: {why}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(
            f"{path}: the key file may be read by others (mode {stat.S_IMODE(mode):o}); "
            "allowed: 600 or 400"
        )
    if len(data) != KEY_BYTES:
        raise SigningError(f"{path}: a key file holds {KEY_BYTES} bytes, this one {len(data)}")
    return data


def timestamp_now(utc_s: float | None = None) -> int:
    """The signing timestamp of `utc_s` (default: now)."""
    now = time.time() if utc_s is None else utc_s
    return int((now - MAVLINK_EPOCH_UTC_S) * TICKS_PER_S)


class SigningClock:
    """The timestamps one key signs with: never behind the clock, and never at or behind the
    last one signed, by this process or an earlier one (its `.timestamp` file, kept
    :data:`TIMESTAMP_SAVE_TICKS` ahead of what is signed, so a crash loses nothing)."""

    def __init__(self, key_path: Path) -> None:
        self.path = Path(f"{key_path}.timestamp")
        saved = 0
        try:
            saved = int(self.path.read_text().strip() or 0)
        except FileNotFoundError:
            pass
        except (OSError, ValueError) as exc:
            raise SigningError(f"{self.path}: not a signing timestamp: {exc}") from None
        self.start = max(timestamp_now(), saved + 1)
        self._saved = self.start - 1
        self.reserve(self.start)

    def reserve(self, timestamp: int) -> None:
        """Keep the file ahead of `timestamp` (call as signing goes on)."""
        if timestamp < self._saved:
            return
        self._saved = timestamp + TIMESTAMP_SAVE_TICKS
        tmp = self.path.with_name(self.path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(f"{self._saved}\n")
        os.replace(tmp, self.path)


class FrameSigner:
    """Signs the ground station's frames for one link, keeping each frame as it is (MAVSDK's
    system ID, component ID, sequence and payload); one datagram at a time.

    It works on the bytes (MAVLink 2 framing: set the signed flag, the CRC again, then link
    ID, timestamp and SHA-256 signature): re-packing a decoded message with pymavlink cost
    the guard's thread too much (`docs/DECISIONS.md`, 2026-12-21; `benchmarks/signing.py`).
    pymavlink checks its output in the tests. MAVLink 1 frames, and messages this dialect
    does not know (no CRC extra to sign them with), are dropped: a vehicle with a key would
    refuse them.
    """

    def __init__(self, key: bytes, link_id: int, clock: SigningClock) -> None:
        if not 0 <= link_id <= 255:
            raise SigningError(f"link_id {link_id}: allowed 0–255")
        self._key = key
        self._link_id = link_id
        self._timestamp = clock.start
        self._clock = clock
        self.signed = 0
        self.dropped = 0

    def sign(self, datagram: bytes) -> bytes:
        """The datagram's MAVLink 2 frames, each signed; anything else in it dropped."""
        out = bytearray()
        at = 0
        while at + _HEADER_BYTES + _CRC_BYTES <= len(datagram):
            if datagram[at] != mavlink.PROTOCOL_MARKER_V2:
                self.dropped += 1
                break  # MAVLink 1 or garbage: the rest of the datagram cannot be framed
            length, incompat = datagram[at + 1], datagram[at + 2]
            end = at + _HEADER_BYTES + length + _CRC_BYTES
            total = end + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if incompat & _SIGNED else 0)
            if total > len(datagram):
                self.dropped += 1
                break
            msg_id = int.from_bytes(datagram[at + 7 : at + 10], "little")
            kind = mavlink.mavlink_map.get(msg_id)
            if kind is None:
                self.dropped += 1
            else:
                out += self._signed(datagram[at : end - _CRC_BYTES], kind.crc_extra)
            at = total
        self._clock.reserve(self._timestamp)
        return bytes(out)

    def _signed(self, unsigned: bytes, crc_extra: int) -> bytes:
        frame = bytearray(unsigned)
        frame[2] |= _SIGNED
        crc = mavlink.x25crc(bytes(frame[1:]))
        crc.accumulate(bytes((crc_extra,)))
        frame += crc.crc.to_bytes(2, "little")
        self._timestamp = max(self._timestamp + 1, timestamp_now())
        frame.append(self._link_id)
        frame += self._timestamp.to_bytes(6, "little")
        frame += hashlib.sha256(self._key + frame).digest()[:6]
        self.signed += 1
        return bytes(frame)


class SignatureCheck:
    """What one link's frames say of a key: signed with it, signed otherwise, or unsigned
    (counts), by pymavlink's own check; for the preflight to read."""

    def __init__(self, key: bytes) -> None:
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        s = self._parser.signing
        s.secret_key = key
        s.timestamp = timestamp_now()
        s.allow_unsigned_callback = lambda _mav, _msgid: True  # counted, not refused

    def feed(self, datagram: bytes) -> None:
        try:
            self._parser.parse_buffer(datagram)
        except Exception:  # a garbled datagram says nothing of the key
            return

    @property
    def counts(self) -> tuple[int, int, int]:
        """(good signatures, bad signatures, unsigned frames) so far."""
        s = self._parser.signing
        return s.goodsig_count, s.badsig_count, s.unsigned_count - s.badsig_count
