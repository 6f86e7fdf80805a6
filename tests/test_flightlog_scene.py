"""The scene's geometry and colours, the live view's address, its channels, and its bad
input."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.cli import main as groundstation_main
from groundstation.flightlog import scene as sc
from groundstation.flightlog.live import LiveAddress, LiveServer
from groundstation.flightlog.recorder import flight_channels
from groundstation.model import rotation_body_to_ned

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from foxglove_client import LiveClient

PLAN = Path(__file__).resolve().parents[1] / "missions" / "plans" / "hardware.plan.json"
angles = st.floats(-math.pi, math.pi)


@given(st.tuples(angles, st.floats(-1.5, 1.5), angles), st.tuples(*[st.floats(-5, 5)] * 3))
def test_quaternion_and_rotate_agree_with_the_models_rotation(euler, v):
    q = sc.quaternion_321(euler)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    expected = rotation_body_to_ned(np.array(euler)) @ np.array(v)
    np.testing.assert_allclose(sc.rotate(q, v), expected, atol=1e-12)


def test_ned_sits_in_enu_with_down_pointing_down():
    q = sc._NED_IN_ENU
    np.testing.assert_allclose(sc.rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(sc.rotate(q, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(sc.rotate(q, (0.0, 0.0, 1.0)), (0.0, 0.0, -1.0), atol=1e-15)


def test_cable_colour_is_green_at_hover_red_at_tmax():
    assert sc.tension_rgba(2.5, 2.5, 4.5) == (0.0, 1.0, 0.0, 1.0)
    assert sc.tension_rgba(1.0, 2.5, 4.5) == (0.0, 1.0, 0.0, 1.0)
    assert sc.tension_rgba(3.5, 2.5, 4.5) == (1.0, 1.0, 0.0, 1.0)
    assert sc.tension_rgba(4.5, 2.5, 4.5) == (1.0, 0.0, 0.0, 1.0)
    assert sc.tension_rgba(9.0, 2.5, 4.5) == (1.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize(
    ("text", "host", "port"),
    [("127.0.0.1:8765", "127.0.0.1", 8765), ("localhost:0", "localhost", 0), ("[::1]:9", "::1", 9)],
)
def test_live_address(text, host, port):
    assert LiveAddress.parse(text) == LiveAddress(host, port)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("8765", "expected HOST:PORT"),
        ("example.org:80", "not an IP address"),
        ("127.0.0.1:65536", "allowed 0..65535"),
        ("127.0.0.1:x", "allowed 0..65535"),
    ],
)
def test_a_bad_foxglove_address_is_exit_2_naming_the_flag(text, says, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        groundstation_main(
            [
                "fly",
                "--headless",
                "--mock",
                "--plan",
                "x.plan.json",
                "--log-dir",
                str(tmp_path),
                "--foxglove",
                text,
            ]
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--foxglove" in err and says in err, err
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_foxglove_port_in_use_is_exit_2_before_anything_flies(capsys, tmp_path):
    with LiveServer(LiveAddress("127.0.0.1", 0)) as taken:
        address = f"127.0.0.1:{taken.port}"
        rc = groundstation_main(
            [
                "fly",
                "--headless",
                "--mock",
                "--plan",
                str(PLAN),
                "--log-dir",
                str(tmp_path),
                "--foxglove",
                address,
            ]
        )
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--foxglove 127.0.0.1:{taken.port}" in err and "nothing armed" in err, err
    assert not list(tmp_path.iterdir())  # no log, no mock


def test_the_live_server_has_every_flight_channel_before_a_client_connects():
    """A channel created while a Foxglove client connects can reach it advertised but unknown
    to the server's side of it, which refuses the subscription (CI lost /vehicle/0/battery so:
    "attempted to subscribe to unknown channel: 1"). The flight's channels therefore exist
    before the server listens: a client is advertised every one of them on connecting, before
    any recorder runs, and gets a message on each; the recorder's channels are the same."""
    specs = flight_channels(4)
    with LiveServer(LiveAddress("127.0.0.1", 0), specs) as server:
        client = LiveClient(server.url)
        try:
            assert client.connected.wait(20), client.error
            deadline = time.monotonic() + 20
            while len(client.channels) < len(specs) and time.monotonic() < deadline:
                time.sleep(0.02)
            advertised = sorted(ch["topic"] for ch in client.channels.values())
            assert advertised == sorted(spec.topic for spec in specs)
            channels = [server.channel(*spec) for spec in specs]  # the recorder's calls
            assert all(c is server.channel(*spec) for c, spec in zip(channels, specs, strict=True))
            while len(client.topics()) < len(specs) and time.monotonic() < deadline:
                for c in channels:  # until the client's subscriptions are in
                    c.log(b"{}", log_time=time.time_ns())
                time.sleep(0.05)
            assert set(client.topics()) == {spec.topic for spec in specs}, client.topics()
        finally:
            client.stop()
    assert client.error is None, repr(client.error)
