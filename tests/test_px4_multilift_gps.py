"""Real PX4 on the multilift physics under GPS navigation, one instance, no mission: EKF2
takes the simulated receiver (HIL_GPS) for a 3D fix, sets its global origin from it and
becomes armable.

Needs GROUNDSTATION_PX4 (see tests/conftest.py); runs one at a time with the other PX4 tests.
"""

from __future__ import annotations

import math
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.process import MockChild
from groundstation.sitl.hil.sensors import GpsNoise
from groundstation.sitl.px4 import Px4Instance, take_instances

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4"), pytest.mark.timeout(180)]

FIX_WITHIN_S = 30.0  # from PX4's "ready" to a 3D fix, a global origin and armable
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def test_one_px4_gets_a_3d_fix_its_origin_and_becomes_armable_from_the_simulated_gps(
    px4_build, tmp_path
):
    """One PX4 (airframe 10016) on the lockstep simulator with GPS navigation, alone on the
    ground at the default home: GPS_RAW_INT shows the 3D fix, the satellites and the
    accuracy the receiver reports; GPS_GLOBAL_ORIGIN (its first fix) lies within the
    receiver's error of where the vehicle stands; SYS_STATUS says armable; all within
    FIX_WITHIN_S of PX4's start."""
    (lock,) = take_instances(1)
    bin_dir = px4_build.make_bin(tmp_path / "bin", "multilift")
    sim = MockChild(
        [
            sys.executable,
            "-m",
            "groundstation.sitl.hil",
            "--instances",
            str(lock.instance),
            "--spawn-ned",
            "[[0, 0]]",
            "--navigation",
            "gps",
            "--no-payload",
            "--status-interval",
            "0",
            "--exit-with-parent",
        ]
    ).start()
    px4 = Px4Instance(px4_build, lock, tmp_path / "px4", bin_dir, None, "gps", "multilift")
    got: dict[str, object] = {}
    armable = False
    try:
        px4.start()
        px4.wait_ready(60)
        t0 = time.monotonic()
        px4.wait_position(FIX_WITHIN_S)
        api = mavutil.mavlink_connection(f"udpin:127.0.0.1:{px4.ports.api_send}", source_system=255)
        try:
            while time.monotonic() - t0 < FIX_WITHIN_S and not (armable and len(got) == 2):
                api.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                api.mav.command_long_send(
                    px4.system_id,
                    1,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
                end = time.monotonic() + 0.5
                while time.monotonic() < end:
                    m = api.recv_match(
                        type=["GPS_RAW_INT", "GPS_GLOBAL_ORIGIN", "SYS_STATUS"],
                        blocking=True,
                        timeout=0.1,
                    )
                    if m is None:
                        continue
                    if m.get_type() == "SYS_STATUS":
                        armable = armable or bool(m.onboard_control_sensors_health & PREARM)
                    elif m.get_type() != "GPS_RAW_INT" or m.fix_type >= 3:
                        got[m.get_type()] = m
            took_s = time.monotonic() - t0
        finally:
            api.close()
    finally:
        px4.stop()
        sim.stop()
    print(
        f"PX4 multilift GPS: fix, origin and armable {took_s:.1f} s after 'ready'; "
        f"{ {k: str(v) for k, v in got.items()} }"
    )
    assert armable and set(got) == {"GPS_RAW_INT", "GPS_GLOBAL_ORIGIN"}, (armable, got)
    noise, home = GpsNoise(), GeoOrigin()
    gps = got["GPS_RAW_INT"]
    assert gps.fix_type == 3 and gps.satellites_visible == noise.satellites
    eph_cm, epv_cm = round(noise.eph_m * 100), round(noise.epv_m * 100)  # as HIL_GPS has them
    assert gps.h_acc == 10 * eph_cm and gps.v_acc == 10 * epv_cm  # mm
    origin = got["GPS_GLOBAL_ORIGIN"]
    n, e, d = home.to_local(origin.latitude * 1e-7, origin.longitude * 1e-7, origin.altitude * 1e-3)
    assert math.hypot(n, e) < 4 * noise.eph_m and abs(d) < 4 * noise.epv_m, (n, e, d)
