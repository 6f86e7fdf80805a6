"""A mock vehicle provisioned with a key refuses, as PX4 does, what is not signed with it,
each measured from outside the ground station (a pymavlink client on the vehicle's port and
the mock's ground truth): the vehicle's state is unchanged every time."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.signing import FrameSigner, SigningClock, create_key_file
from groundstation.mock.fleet import MockPorts
from groundstation.mock.link import free_udp_ports
from groundstation.mock.process import MockProcess

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


class Client:
    """A second ground station (system 246) on vehicle 1's listen port."""

    def __init__(self, port: int) -> None:
        self.target = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", free_udp_ports(1)[0]))
        self.mav = mavlink.MAVLink(None, srcSystem=246, srcComponent=190)

    def frame(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def command(self, cmd: int, *params: float) -> bytes:
        p = [*params, *[0.0] * (7 - len(params))]
        return self.frame(self.mav.command_long_encode(1, 1, cmd, 0, *p))

    def setpoint(self) -> bytes:
        return self.frame(
            self.mav.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b100111111000, 0.0, 0.0, -2.0, *[0.0] * 8
            )
        )

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)


def _wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.05)
    raise AssertionError(f"no {what} within {timeout_s} s")


@pytest.mark.timeout(60)
def test_unsigned_other_key_replayed_and_armed_setup_signing_are_refused(tmp_path):
    key_path, other_path, new_path = (tmp_path / f"{n}.key" for n in ("v1", "other", "new"))
    key, other, new = (create_key_file(p) for p in (key_path, other_path, new_path))
    with MockProcess(extra_args=[f"--signing-key=1={key_path}"]) as mock:
        client = Client(mock.ports.listen_ports[0])
        sign = FrameSigner(key, 2, SigningClock(key_path)).sign
        stranger = FrameSigner(other, 2, SigningClock(other_path)).sign

        def v1() -> dict:
            return mock.truth()["vehicles"][0]

        def refused_more(before: int):
            return _wait(lambda: v1()["rx_refused"] > before and v1(), 3, "refusal")

        start = v1()
        assert start["signing"] and not start["armed"] and start["last_setpoint_s"] is None
        # an unsigned setpoint: refused, no setpoint taken
        client.send(client.setpoint())
        after = refused_more(start["rx_refused"])
        assert after["last_setpoint_s"] is None
        # an arm signed with another key: refused, still disarmed
        client.send(stranger(client.command(ARM, 1)))
        after = refused_more(after["rx_refused"])
        assert not after["armed"]
        # an unsigned arm: refused
        client.send(client.command(ARM, 1))
        after = refused_more(after["rx_refused"])
        assert not after["armed"]
        # signed with the key: taken (the control case)
        captured_arm = sign(client.command(ARM, 1))
        client.send(captured_arm)
        _wait(lambda: v1()["armed"], 3, "arming by a signed command")
        # an unsigned disarm while armed: refused, still armed
        before = v1()["rx_refused"]
        client.send(client.command(ARM, 0))
        assert refused_more(before)["armed"]
        # SETUP_SIGNING while armed, signed with the key: refused, the old key still holds
        client.send(sign(client.frame(client.mav.setup_signing_encode(1, 1, list(new), 1))))
        time.sleep(0.3)
        before = v1()["rx_refused"]
        client.send(FrameSigner(new, 2, SigningClock(new_path)).sign(client.command(ARM, 0)))
        assert refused_more(before)["armed"]
        # disarmed by a signed command, then the captured arm replayed: refused
        client.send(sign(client.command(ARM, 0)))
        _wait(lambda: not v1()["armed"], 3, "disarming by a signed command")
        before = v1()["rx_refused"]
        client.send(captured_arm)
        assert not refused_more(before)["armed"]


@pytest.mark.wall_s(9)
@pytest.mark.timeout(90)
def test_keys_new_provision_and_check_on_the_mock(tmp_path, capsys):
    """`groundstation keys` on a fleet whose links are signed: make the keys, give vehicle
    1 its key (the others already have theirs), and check that all five sign with them."""
    from groundstation.cli import main
    from groundstation.fleet.config import dump_fleet, load_fleet, with_urls

    from .test_signing_flight import signed_fleet

    signed, _ = signed_fleet(tmp_path)
    ports = MockPorts.free(4)
    urls = ports.urls()
    fleet_path = tmp_path / "fleet.toml"
    for v in [*signed.vehicles, signed.payload]:
        v.signing.key_path.unlink()  # `keys new` makes them
    fleet_path.write_text(dump_fleet(with_urls(signed, urls[:4], urls[4]), tmp_path))
    fleet = load_fleet(fleet_path)
    assert main(["keys", "new", str(fleet_path)]) == 0
    out = capsys.readouterr().out
    assert out.count(": new key in ") == 5
    keys = [
        f"--signing-key={v.system_id}={v.signing.key_path}"
        for v in [*fleet.vehicles[1:], fleet.payload]
    ]
    mock = MockProcess(ports=ports, sysids=(1, 2, 3, 4), extra_args=keys)
    with mock:
        assert main(["keys", "check", str(fleet_path), "--listen", "2.5"]) == 1
        out = capsys.readouterr().out
        assert "vehicle1: unsigned" in out and "vehicle2: signs with its key" in out, out
        provisioned = main(["keys", "provision", str(fleet_path), "--listen", "2.5"])
        out = capsys.readouterr().out
        assert provisioned == 0, (out, mock.truth()["vehicles"][0])
        assert "vehicle1: SETUP_SIGNING sent to system 1" in out
        assert out.count("signs with its key") == 5, out
        assert mock.truth()["vehicles"][0]["signing"]
    for v in [*fleet.vehicles, fleet.payload]:
        assert v.signing.key_path.read_bytes() not in out.encode()
