"""MAVLink 2 signing: key files, timestamps that only grow, the ground station's signer, and
the mock's link holding PX4's rules by pymavlink's own check."""

from __future__ import annotations

import hashlib
import os
import re
import socket
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.config import (
    FleetConfigError,
    LinkSigning,
    dump_fleet,
    load_fleet,
    parse_fleet,
)
from groundstation.fleet.signing import (
    KEY_BYTES,
    TIMESTAMP_SAVE_TICKS,
    FrameSigner,
    SignatureCheck,
    SigningClock,
    SigningError,
    create_key_file,
    key_from_passphrase,
    load_key,
    timestamp_now,
)
from groundstation.mock.link import MavlinkLink, free_udp_ports
from groundstation.tomlfile import read_toml


def _gcs(seq: int = 41) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    mav.seq = seq
    return mav


def _setpoint(mav: mavlink.MAVLink) -> bytes:
    msg = mav.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b100111111000, 1.0, 2.0, -3.0, *[0.0] * 8
    )
    return msg.pack(mav)


def test_key_files_are_private_never_overwritten_and_checked(tmp_path):
    path = tmp_path / "vehicle1.key"
    key = create_key_file(path)
    assert len(key) == KEY_BYTES and os.stat(path).st_mode & 0o777 == 0o600
    assert load_key(path) == key
    with pytest.raises(SigningError, match="already there; not overwritten"):
        create_key_file(path)
    assert load_key(path) == key
    os.chmod(path, 0o644)
    with pytest.raises(SigningError, match=r"vehicle1.key: the key file may be read by others"):
        load_key(path)
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 31)
    short.chmod(0o600)
    with pytest.raises(SigningError, match="holds 32 bytes, this one 31"):
        load_key(short)
    with pytest.raises(SigningError, match="cannot read the key file"):
        load_key(tmp_path / "none.key")
    assert key_from_passphrase("lab day") == hashlib.sha256(b"lab day").digest()


def test_timestamps_only_grow_across_restarts_even_with_the_clock_behind(tmp_path):
    key_path = tmp_path / "k.key"
    before = timestamp_now()
    first = SigningClock(key_path)
    assert before <= first.start <= timestamp_now()  # the clock's, as it was made
    ahead = timestamp_now() + 10 * TIMESTAMP_SAVE_TICKS  # signed by a clock running fast
    first.reserve(ahead)
    second = SigningClock(key_path)  # a restart: the file is ahead of what was signed
    assert second.start > ahead
    (tmp_path / "k.key.timestamp").write_text("garbage\n")
    with pytest.raises(SigningError, match=r"k.key.timestamp: not a signing timestamp"):
        SigningClock(key_path)


def test_the_signer_keeps_the_frame_and_pymavlink_takes_it_once(tmp_path):
    key = create_key_file(tmp_path / "k.key")
    signer = FrameSigner(key, 7, SigningClock(tmp_path / "k.key"))
    signed = signer.sign(_setpoint(_gcs()))
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key, rx.signing.timestamp = key, timestamp_now()
    (msg,) = rx.parse_buffer(signed)
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.get_signed()
    assert (msg.get_seq(), msg.get_srcSystem(), msg.get_srcComponent()) == (41, 245, 190)
    assert (msg.x, msg.y, msg.z, msg.get_link_id()) == (1.0, 2.0, -3.0, 7)
    assert [m.get_type() for m in rx.parse_buffer(signed)] == ["BAD_DATA"]  # a replay


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_the_signer_never_raises_and_signs_only_whole_frames(tmp_path_factory, data):
    key = bytes(range(32))
    clock_dir = tmp_path_factory.mktemp("clock")
    out = FrameSigner(key, 0, SigningClock(clock_dir / "k.key")).sign(data)
    check = SignatureCheck(key)
    check.feed(out)
    _, bad, unsigned = check.counts
    assert bad == 0 and unsigned == 0


def test_the_check_counts_good_other_key_and_unsigned(tmp_path):
    key = create_key_file(tmp_path / "a.key")
    other = create_key_file(tmp_path / "b.key")
    check = SignatureCheck(key)
    check.feed(FrameSigner(key, 1, SigningClock(tmp_path / "a.key")).sign(_setpoint(_gcs(1))))
    check.feed(FrameSigner(other, 1, SigningClock(tmp_path / "b.key")).sign(_setpoint(_gcs(2))))
    check.feed(_setpoint(_gcs(3)))
    assert check.counts == (1, 1, 1)


def test_a_mock_link_with_a_key_holds_px4s_rules(tmp_path):
    """Signed with its key: taken. Unsigned (but HEARTBEAT), another key, or a replay:
    refused and counted. What it sends is signed."""
    key = create_key_file(tmp_path / "v.key")
    other = create_key_file(tmp_path / "o.key")
    vehicle_port, gcs_port = free_udp_ports(2)
    link = MavlinkLink(1, 1, vehicle_port, gcs_port)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(2.0)
    try:
        link.set_signing_key(key)
        signer = FrameSigner(key, 1, SigningClock(tmp_path / "v.key"))
        stranger = FrameSigner(other, 1, SigningClock(tmp_path / "o.key"))
        mav = _gcs()
        arm = mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        ).pack(mav)
        signed_arm = signer.sign(arm)
        heartbeat = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0).pack(mav)
        sends = [signed_arm, _setpoint(mav), stranger.sign(_setpoint(mav)), signed_arm, heartbeat]
        for datagram in sends:
            gcs.sendto(datagram, ("127.0.0.1", vehicle_port))
        got: list = []
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += link.receive(0.0)
            time.sleep(0.01)
        assert [m.get_type() for m in got] == ["COMMAND_LONG", "HEARTBEAT"]
        assert link.stats.rx_refused == 3  # unsigned setpoint, another key, the replay
        link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3), 0.0)
        check = SignatureCheck(key)
        check.feed(gcs.recvfrom(65535)[0])
        assert check.counts == (1, 0, 0)
        link.set_signing_key(None)
        gcs.sendto(_setpoint(mav), ("127.0.0.1", vehicle_port))
        deadline = time.monotonic() + 2.0
        while not (got := link.receive(0.0)) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [m.get_type() for m in got] == ["SET_POSITION_TARGET_LOCAL_NED"]
    finally:
        link.close()
        gcs.close()


ROOT = Path(__file__).resolve().parents[1]


def _fleet_doc() -> dict:
    return read_toml(ROOT / "missions" / "fleet.toml", "fleet file", FleetConfigError)


@pytest.mark.parametrize(
    ("signing", "says"),
    [
        ({"link_id": 3}, "vehicles[1].signing: missing field key"),
        ({"key": "k", "link_id": 256}, "vehicles[1].signing.link_id = 256: allowed 0..255"),
        ({"key": "k", "link_id": True}, "vehicles[1].signing.link_id = True: allowed 0..255"),
        ({"key": "k", "required": "yes"}, "vehicles[1].signing.required = 'yes': allowed true"),
        ({"key": "k", "salt": 1}, "vehicles[1].signing: unknown field(s) ['salt']"),
        ({"key": ""}, "vehicles[1].signing.key = '': allowed a file path"),
    ],
)
def test_the_fleet_file_names_a_wrong_signing_field(signing, says):
    doc = _fleet_doc()
    doc["vehicles"][1]["signing"] = signing
    with pytest.raises(FleetConfigError, match=re.escape(says)):
        parse_fleet(doc, "f.toml", ROOT / "missions")


def test_a_signed_fleet_file_round_trips(tmp_path):
    doc = _fleet_doc()
    for vehicle in doc["vehicles"]:
        vehicle.pop("params")
    doc["vehicles"][1]["signing"] = {"key": "keys/v2.key", "link_id": 3}
    doc["payload"]["signing"] = {"key": "keys/payload.key", "required": False}
    config = parse_fleet(doc, "f.toml", tmp_path)
    assert config.vehicles[1].signing == LinkSigning((tmp_path / "keys/v2.key").resolve(), 3)
    assert config.vehicles[0].signing is None
    assert config.payload.signing == LinkSigning(
        (tmp_path / "keys/payload.key").resolve(), 0, required=False
    )
    (tmp_path / "fleet.toml").write_text(dump_fleet(config, tmp_path))
    again = load_fleet(tmp_path / "fleet.toml")
    assert again.vehicles == config.vehicles and again.payload == config.payload
