"""The scene's geometry and colours, the live view's address, and its bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.cli import main as groundstation_main
from groundstation.flightlog import scene as sc
from groundstation.flightlog.live import LiveAddress, LiveServer
from groundstation.model import rotation_body_to_ned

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
    [("8765", "expected HOST:PORT"), ("example.org:80", "not an IP address"),
     ("127.0.0.1:65536", "allowed 0..65535"), ("127.0.0.1:x", "allowed 0..65535")],
)  # fmt: skip
def test_a_bad_foxglove_address_is_exit_2_naming_the_flag(text, says, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        groundstation_main(["fly", "--headless", "--mock", "--plan", "x.plan.json",
                            "--log-dir", str(tmp_path), "--foxglove", text])  # fmt: skip
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--foxglove" in err and says in err, err
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_foxglove_port_in_use_is_exit_2_before_anything_flies(capsys, tmp_path):
    with LiveServer(LiveAddress("127.0.0.1", 0)) as taken:
        address = f"127.0.0.1:{taken.port}"
        rc = groundstation_main(["fly", "--headless", "--mock", "--plan", str(PLAN),
                                 "--log-dir", str(tmp_path), "--foxglove", address])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--foxglove 127.0.0.1:{taken.port}" in err and "nothing armed" in err, err
    assert not list(tmp_path.iterdir())  # no log, no mock
