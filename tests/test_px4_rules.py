"""PX4's rules (`groundstation/px4.py`) and what flying PX4 needs of the flight software, unit
by unit: modes and commands, the offboard signal, auto-disarm, the land detector and the
descent it needs, failsafe and battery actions, forwarded heartbeats, SITL ports; the mock
following the same rules; frames from GPS origins, fleet files the SITL launcher writes, drag
and trim, MAVSDK's repeated log lines, power without battery current."""

from __future__ import annotations

import logging
import math
import socket
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.control import VehicleSetpoints
from groundstation.fleet.config import (
    FleetConfigError,
    Frames,
    Limits,
    dump_fleet,
    load_fleet,
    parse_fleet,
)
from groundstation.fleet.fleet import MavsdkLogRouter
from groundstation.fleet.frames import FrameError, frame_offsets_ned_m
from groundstation.fleet.guard import heartbeat_senders
from groundstation.fleet.snapshot import VehicleTelemetry
from groundstation.geo import GeoOrigin
from groundstation.mission.profiles import DescentProfile
from groundstation.mission.shaping import Demand, PayloadTrim, SetpointShaper
from groundstation.mock.autopilot import Autopilot
from groundstation.mock.fleet import MockPorts
from groundstation.mock.link import MavlinkLink, free_udp_ports
from groundstation.mock.px4_params import ParamStore
from groundstation.sitl.px4 import MAX_INSTANCE, InstancePorts, Px4Build, Px4Error

from .test_mock_units import _cmd, _snap


def _setpoint(ap: Autopilot, t: float, vz: float) -> None:
    """An offboard setpoint (position, velocity and acceleration, as the fleet sends) down at
    `vz` m/s."""
    ap.handle(
        mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 3072, 0, 0, 0.5, 0, 0, vz, 0, 0, 0, 0, 0
        ),
        t,
    )


ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
GROUND_PUSH_M = px4.GROUND_PUSH_M


def test_modes_and_commands_are_px4s_numbers_and_the_mock_reports_them():
    assert px4.custom_mode(*px4.MODES["HOLD"]) == 0x03040000
    assert px4.custom_mode(*px4.MODES["OFFBOARD"]) == 6 << 16
    assert px4.set_mode_params("OFFBOARD") == (1, 6, 0)  # what the fleet sends
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    beat = next(m for m in ap.update(0.0, _snap(0.0)) if m.get_type() == "HEARTBEAT")
    assert beat.custom_mode == 0x03040000 and beat.base_mode == 29
    assert beat.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert _cmd(ap, 0.1, 400, 1) == mavlink.MAV_RESULT_ACCEPTED
    beat = next(m for m in ap.update(1.1, _snap(1.1)) if m.get_type() == "HEARTBEAT")
    assert beat.base_mode == 157  # armed
    assert _cmd(ap, 1.2, 176, *px4.set_mode_params("OFFBOARD")) != mavlink.MAV_RESULT_ACCEPTED
    assert _cmd(ap, 1.3, 400, 0, px4.FORCE_DISARM_MAGIC) == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.armed


def test_the_offboard_signal_is_lost_after_com_of_loss_t_for_the_ground_station_and_the_mock():
    assert not px4.offboard_signal_lost(px4.COM_OF_LOSS_T_S)
    assert px4.offboard_signal_lost(px4.COM_OF_LOSS_T_S + 1e-6)
    assert px4.offboard_signal_lost(0.6, com_of_loss_t_s=0.5)
    assert px4.offboard_loss_starts_s(10.0) == 10.0 + px4.COM_OF_LOSS_T_S
    assert Limits().offboard_loss_timeout_s == px4.COM_OF_LOSS_T_S  # the fleet's default
    assert ParamStore()["COM_OF_LOSS_T"] == px4.COM_OF_LOSS_T_S  # the mock's
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.params.set("COM_OBL_RC_ACT", 4)  # the fleet's: Land
    ap.update(0.0, _snap(0.0))
    _cmd(ap, 0.1, 400, 1)
    _setpoint(ap, 0.2, 0.0)
    assert _cmd(ap, 0.3, 176, *px4.set_mode_params("OFFBOARD")) == mavlink.MAV_RESULT_ACCEPTED
    ap.update(0.2 + px4.COM_OF_LOSS_T_S - 0.05, _snap(1.0, z=-1.0))
    assert ap.mode == "OFFBOARD"
    ap.update(0.2 + px4.COM_OF_LOSS_T_S + 0.05, _snap(1.3, z=-1.0))
    assert ap.mode == px4.OFFBOARD_LOSS_MODES[4] == "LAND" and ap.failsafe == "offboard"


def test_failsafe_and_battery_actions_map_to_px4s_modes():
    assert [px4.OFFBOARD_LOSS_MODES[a] for a in (0, 3, 4, 5)] == ["POSCTL", "RTL", "LAND", "HOLD"]
    assert px4.DATALINK_LOSS_MODES[3] == "LAND" and 0 not in px4.DATALINK_LOSS_MODES
    assert set(px4.FAILSAFE_DISARM_ACTIONS).isdisjoint(px4.OFFBOARD_LOSS_MODES)
    assert px4.low_battery_mode(0, 3) is None  # the fleet's COM_LOW_BAT_ACT: warn only
    assert px4.low_battery_mode(2, 1) is None  # low: a warning
    assert [px4.low_battery_mode(a, 2) for a in (1, 2, 3)] == ["RTL", "LAND", "RTL"]
    assert px4.low_battery_mode(3, 3) == "LAND"
    assert px4.battery_below(0.149, 0.15) and not px4.battery_below(0.15, 0.15)
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.update(0.0, _snap(0.0, soc=ap.params["BAT_CRIT_THR"] - 0.01))
    assert _cmd(ap, 0.1, 400, 1) == mavlink.MAV_RESULT_DENIED  # PX4 arms not below BAT_CRIT_THR


def test_auto_disarm_follows_com_disarm_prflt_on_the_mock():
    assert px4.auto_disarm_due(10.1, px4.COM_DISARM_PRFLT_S)
    assert not px4.auto_disarm_due(9.9, px4.COM_DISARM_PRFLT_S)
    assert not px4.auto_disarm_due(1e6, 0.0)  # ≤ 0: never
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.update(0.0, _snap(0.0))
    _cmd(ap, 0.1, 400, 1)
    ap.update(0.1 + px4.COM_DISARM_PRFLT_S - 0.05, _snap(10.0))
    assert ap.armed
    ap.update(0.1 + px4.COM_DISARM_PRFLT_S + 0.05, _snap(10.2))
    assert not ap.armed and ap.disarm_reason == "Disarmed by auto preflight disarming"


def test_the_land_detector_needs_a_descent_of_1_1_times_lndmc_z_vel_max():
    threshold = px4.LAND_DESCENT_FACTOR * px4.LNDMC_Z_VEL_MAX_MPS
    assert threshold == pytest.approx(0.275)
    assert px4.descent_commanded(threshold) and not px4.descent_commanded(threshold - 0.01)
    assert not px4.descent_commanded(0.0)
    assert px4.descent_commanded(0.5)  # the fleet's descent speed
    assert px4.landing_detected_after_s() == pytest.approx(3.0)
    store = ParamStore()
    assert (store["LNDMC_Z_VEL_MAX"], store["LNDMC_TRIG_TIME"]) == (
        px4.LNDMC_Z_VEL_MAX_MPS,
        px4.LNDMC_TRIG_TIME_S,
    )


def test_forwarded_heartbeats_of_non_vehicles_are_not_vehicles():
    assert px4.heartbeat_is_vehicle(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert not px4.heartbeat_is_vehicle(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
    assert not px4.heartbeat_is_vehicle(18, mavlink.MAV_AUTOPILOT_INVALID)  # a companion
    enc = mavlink.MAVLink(None, srcSystem=252, srcComponent=191)
    simulator = mavlink.MAVLink_heartbeat_message(18, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    datagram = simulator.pack(enc)
    assert heartbeat_senders(datagram, autopilots_only=True) == set()  # a vehicle's slot
    assert heartbeat_senders(datagram, autopilots_only=False) == {252}  # the payload's


def test_no_current_sensor_is_not_a_measured_current():
    assert not px4.battery_current_measured(px4.NO_CURRENT_SENSOR_A)
    assert not px4.battery_current_measured(math.nan)
    assert px4.battery_current_measured(0.0) and px4.battery_current_measured(12.5)
    none_a = px4.NO_CURRENT_SENSOR_A
    v = VehicleTelemetry(
        1,
        1,
        True,
        0.0,
        False,
        "HOLD",
        False,
        True,
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        0.0,
        12.0,
        none_a,
        0.9,
        "",
        0.0,
    )
    assert not v.current_measured and math.isnan(v.battery_power_w)


def test_gps_frames_carry_each_vehicle_by_its_origin_and_shared_ones_must_agree():
    config = replace(load_fleet(FLEET), frames=Frames("gps"))
    home = GeoOrigin()
    spots = [(1.15, -0.82, 0.0), (1.15, 0.82, -0.3), (-1.15, 0.82, 0.0), (-1.15, -0.82, 0.1)]
    origins = [GeoOrigin(*home.to_global(p)) for p in spots]
    offsets = frame_offsets_ned_m(config, origins, home)
    assert np.allclose(offsets, spots, atol=1e-6)
    with pytest.raises(FrameError, match=r"none from vehicle3, payload"):
        frame_offsets_ned_m(config, [*origins[:2], None, origins[3]], None)
    shared = replace(config, frames=Frames("shared"))
    assert not frame_offsets_ned_m(shared, [None] * 4, None).any()  # motion capture
    assert not frame_offsets_ned_m(shared, [home] * 4, home).any()
    with pytest.raises(FrameError, match=r"vehicle1 and vehicle2 lie 1\.67 m apart"):
        frame_offsets_ned_m(shared, origins, home)


def test_gps_frames_with_ground_heights_put_every_grounded_vehicle_at_height_zero():
    """`frames.heights = "ground"`: the horizontal offsets from the GPS origins as before, the
    vertical from where each vehicle stands (its local down on the ground goes to 0), so four
    first-fix altitudes metres apart do not become four heights; a vehicle not known to be
    on the ground is refused, and the fleet file says which."""
    config = replace(load_fleet(FLEET), frames=Frames("gps", "ground"))
    home = GeoOrigin()
    spots = [(1.15, -0.82, 1.9), (1.15, 0.82, 1.25), (-1.15, 0.82, 2.8), (-1.15, -0.82, 0.6)]
    origins = [GeoOrigin(*home.to_global(p)) for p in spots]
    grounded = [0.05, -0.02, 0.0, 0.31]  # each EKF's local down as it stands
    offsets = frame_offsets_ned_m(config, origins, home, grounded)
    assert np.allclose(offsets[:, :2], np.array(spots)[:, :2], atol=1e-6)
    assert np.allclose(offsets[:, 2] + grounded, 0.0)
    with pytest.raises(FrameError, match=r"on the ground.*not vehicle2"):
        frame_offsets_ned_m(config, origins, home, [0.0, None, 0.0, 0.0])
    with pytest.raises(FrameError, match=r"not vehicle1, vehicle2, vehicle3, vehicle4"):
        frame_offsets_ned_m(config, origins, home)
    text = dump_fleet(config, FLEET.parent)
    assert 'heights = "ground"' in text
    assert parse_fleet(tomllib.loads(text), config.source, FLEET.parent) == config
    shared = tomllib.loads(text)
    shared["frames"]["origins"] = "shared"
    with pytest.raises(FleetConfigError, match=r"heights = 'ground' needs frames.origins"):
        parse_fleet(shared, config.source, FLEET.parent)
    assert "heights" not in dump_fleet(replace(config, frames=Frames("gps")), FLEET.parent)


@settings(max_examples=60, deadline=None)
@given(
    origins=st.sampled_from(["shared", "gps"]),
    virtual=st.booleans(),
    mass=st.floats(0.1, 50),
    drag=st.floats(0, 19.9),
    bound=st.floats(0.1, 5),
    ids=st.permutations([3, 7, 9, 200]),
)
def test_a_written_fleet_file_reads_back_as_the_same_fleet(
    origins, virtual, mass, drag, bound, ids
):
    base = load_fleet(FLEET)
    vehicles = tuple(replace(v, system_id=i) for v, i in zip(base.vehicles, ids, strict=True))
    config = replace(
        base,
        vehicles=vehicles,
        frames=Frames(origins),
        vehicle_mass_kg=mass,
        vehicle_drag_n_per_mps=drag,
        payload=replace(base.payload, virtual=virtual),
        limits=replace(base.limits, tracking_error_max_m=bound),
    )
    text = dump_fleet(config, FLEET.parent)
    again = parse_fleet(tomllib.loads(text), config.source, FLEET.parent)
    assert again == config


def test_the_descent_keeps_commanding_its_speed_on_the_ground():
    start = np.array([[0.0, 0.0, -2.0], [1.0, 0.0, -2.5]])
    ground = np.array([0.0, 0.1])
    profile = DescentProfile(start, ground, hold_until_s=10.0, speed_mps=0.5)
    held = profile.at(9.0)
    assert np.allclose(held.pos_ned_m, start) and not held.vel_ned_mps.any()
    assert profile.end_s == pytest.approx(10.0 + (2.5 + 0.1 + GROUND_PUSH_M) / 0.5)
    late = profile.at(profile.end_s + 60.0)  # long on the ground, not yet disarmed
    assert np.allclose(late.pos_ned_m[:, 2], ground + GROUND_PUSH_M)
    assert np.allclose(late.vel_ned_mps[:, 2], 0.5)  # PX4 lands only while this is commanded
    # vehicle 1's estimate sank 0.8 m below its ground, vehicle 2's is unknown: 1 is told to go
    # on down from where it thinks it is, never to climb back to its floor
    sunk = profile.at(profile.end_s + 60.0, np.array([[0.0, 0.0, 0.8], [1.0, 0.0, np.nan]]))
    assert sunk.pos_ned_m[:, 2] == pytest.approx([0.8 + GROUND_PUSH_M, 0.1 + GROUND_PUSH_M])
    up = profile.at(10.5, np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.5]]))  # still descending
    assert np.allclose(up.pos_ned_m[:, 2], [-1.75, -2.25])  # the push only once at the floor


def test_drag_is_fed_forward_and_the_trim_integrates_the_payload_error_within_its_limit():
    config = load_fleet(FLEET)
    shaper = SetpointShaper(config.model, 1.0, cable_pull=False, drag_n_per_mps=1.0)
    sp = VehicleSetpoints(np.zeros((4, 3)), np.tile([0.5, -0.2, 0.0], (4, 1)), np.zeros((4, 3)))
    assert np.allclose(shaper.shape(Demand(sp)).acc_ned_mps2, sp.vel_ned_mps)
    trim = PayloadTrim(gain_per_s=0.4, limit_m=0.5)
    for k in range(200):  # the payload stands 0.3 m east and 1 m low of its reference
        trim.update(k * 0.02, np.array([0.0, 0.3, 1.0]))
    assert trim.offset_ned_m == pytest.approx([0.0, -0.3 * 0.4 * 3.98, -0.5], abs=1e-9)
    trim.update(4.1, np.array([np.nan, 0.0, 0.0]))  # no estimate: it holds
    assert trim.shifted(sp).pos_ned_m[0] == pytest.approx(trim.offset_ned_m)


def test_the_mock_lands_only_while_a_descent_is_commanded():
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.update(0.0, _snap(0.0))
    assert _cmd(ap, 0.1, 400, 1) == mavlink.MAV_RESULT_ACCEPTED

    def setpoint(t, vz):
        _setpoint(ap, t, vz)

    setpoint(0.2, 0.0)
    assert _cmd(ap, 0.3, 176, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    for k in range(10):  # it flies, then it is back on the ground
        setpoint(0.4 + 0.1 * k, 0.0)
        ap.update(0.4 + 0.1 * k, _snap(0.4 + 0.1 * k, z=-1.0))
    assert ap.in_air
    for k in range(100):  # 10 s on the ground, told to hold below it at vz = 0
        t = 1.4 + 0.1 * k
        setpoint(t, 0.0)
        ap.update(t, _snap(t))
    assert ap.in_air and ap.armed
    for k in range(50):  # the descent commanded: three stages of LNDMC_TRIG_TIME
        t = 11.5 + 0.1 * k
        setpoint(t, 0.5)
        out = ap.update(t, _snap(t))
        if not ap.in_air:
            break
    assert not ap.in_air and px4.landing_detected_after_s() <= t - 11.5 <= 3.3
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Landing detected" for m in out)


def test_a_mock_link_forwards_what_is_not_for_its_vehicle():
    listen, gcs, other = free_udp_ports(3)
    link = MavlinkLink(5, 1, listen, gcs, forwarding=True)
    enc = mavlink.MAVLink(None, srcSystem=252, srcComponent=191)
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as simulator,
    ):
        ground.bind(("127.0.0.1", gcs))
        ground.settimeout(1.0)
        simulator.bind(("127.0.0.1", other))
        beat = mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(enc)
        for_vehicle = mavlink.MAVLink_command_long_message(5, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        simulator.sendto(for_vehicle.pack(enc), ("127.0.0.1", listen))
        simulator.sendto(beat, ("127.0.0.1", listen))
        deadline = time.monotonic() + 1.0
        got = []
        while time.monotonic() < deadline and len(got) < 2:
            got += link.receive(time.monotonic())
        heard = mavlink.MAVLink(None).parse_char(ground.recv(2048))
    link.close()
    assert [m.get_type() for m in got] == ["COMMAND_LONG", "HEARTBEAT"]
    assert heard.get_type() == "HEARTBEAT" and heard.get_srcSystem() == 252  # only that


def test_repeated_mavsdk_lines_pass_once_per_interval_with_their_count(caplog):
    router = MavsdkLogRouter(repeat_s=60.0)
    with caplog.at_level(logging.INFO, logger="mavsdk"):
        for _ in range(50):
            router(2, "Sending message failed", None, None)
        router(2, "something else", None, None)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ["Sending message failed", "something else"]
    router.repeat_s = 0.0
    with caplog.at_level(logging.INFO, logger="mavsdk"):
        router(2, "Sending message failed", None, None)
    assert caplog.records[-1].getMessage().startswith("Sending message failed (and 49 more in")


def test_a_px4_build_is_found_or_named_and_instance_ports_do_not_overlap(tmp_path, monkeypatch):
    monkeypatch.delenv("GROUNDSTATION_PX4", raising=False)
    with pytest.raises(Px4Error, match=r"set GROUNDSTATION_PX4"):
        Px4Build.find()
    with pytest.raises(Px4Error, match=r"not a PX4 SITL build \(expected bin/px4"):
        Px4Build.find(tmp_path)
    (tmp_path / "bin").mkdir()
    (tmp_path / "etc" / "init.d-posix").mkdir(parents=True)
    binary = tmp_path / "bin" / "px4"
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    (tmp_path / "bin" / "px4-commander").write_text("px4")  # a link copied as a plain file
    build = Px4Build.find(tmp_path)
    made = build.make_bin(tmp_path / "run" / "bin")
    assert (made / "px4-commander").resolve() == binary.resolve()
    ports = [set(InstancePorts(i).all()) for i in range(MAX_INSTANCE + 1)]
    assert all(not (a & b) for i, a in enumerate(ports) for b in ports[i + 1 :])
    assert all(px4.SITL_GCS_SEND_PORT not in p for p in ports)  # where every GCS link sends
    assert MAX_INSTANCE == 9 and px4.sitl_system_id(0) == 1
    assert InstancePorts(1).api_send == 14541 and InstancePorts(1).api_listen == 14581
    mock = MockPorts.px4_sitl(4)  # the mock on PX4 SITL's ports
    assert mock.send_ports == tuple(InstancePorts(i).api_send for i in range(4))
    assert mock.listen_ports == tuple(InstancePorts(i).api_listen for i in range(4))
