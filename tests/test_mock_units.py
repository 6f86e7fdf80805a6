"""Socket-free pieces of the mock: fault specs, PX4 rules of the autopilot, param encoding,
the battery, and a loopback link with injected loss."""

from __future__ import annotations

import concurrent.futures
import math
import socket
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.mock.autopilot import Autopilot
from groundstation.mock.battery import BatteryState, LipoParams, battery_step
from groundstation.mock.faults import FaultSchedule, parse_fault
from groundstation.mock.link import (
    FREE_PORT_RANGE,
    LinkCondition,
    MavlinkLink,
    free_udp_ports,
    udp_port_free,
)
from groundstation.mock.px4_params import PX4_PARAMS, decode_param_value, encode_param_value
from groundstation.mock.telemetry import VehicleSnapshot


def test_fault_specs_parse_and_bad_ones_name_the_field_and_range():
    f = parse_fault("packet-loss:vehicle=2,at=5,duration=3,value=30")
    assert (f.kind, f.vehicle, f.at_s, f.duration_s, f.value) == ("packet-loss", 2, 5, 3, 30)
    g = parse_fault("link-loss:vehicle=1,at=HOVER+2.5,duration=1")
    assert (g.at_state, g.at_s) == ("HOVER", 2.5)
    assert parse_fault("battery-low:vehicle=3").value == pytest.approx(0.12)
    assert parse_fault("gust:value=4,dir=90").dir_deg == 90
    for bad, words in [
        ("packet-loss:value=150", ["value", "[0, 100]"]),
        ("latency:vehicle=1", ["value", "[0, 10000]"]),
        ("smoke:vehicle=1", ["kind", "link-loss"]),
        ("arm-refuse:vehicle=0", ["vehicle", "[1, 255]"]),
        ("link-loss:when=3", ["key", "vehicle"]),
        ("link-loss:value=3", ["takes no value"]),
    ]:
        with pytest.raises(ValueError) as err:
            parse_fault(bad)
        assert all(w in str(err.value) for w in words), str(err.value)


def test_fault_schedule_times_and_state_hooks():
    sched = FaultSchedule(
        [
            parse_fault("latency:value=100,at=2,duration=1"),
            parse_fault("link-loss:vehicle=1,at=HOVER+1,duration=2"),
        ]
    )
    assert [f.kind for f in sched.active(2.5)] == ["latency"]
    assert sched.active(3.5) == []
    assert sched.trigger_state("LANDING", 10.0) == 0
    assert sched.trigger_state("HOVER", 10.0) == 1
    assert sched.active(10.5) == [] and [f.kind for f in sched.active(11.5)] == ["link-loss"]
    sched.inject(parse_fault("arm-refuse:duration=1"), 20.0)
    assert [f.kind for f in sched.active(20.5)] == ["arm-refuse"]


def test_int32_params_travel_bytewise():
    assert encode_param_value(1, 6) == pytest.approx(1.401298464324817e-45)
    assert decode_param_value(encode_param_value(10016, 6), 6) == 10016
    assert decode_param_value(encode_param_value(2.5, 9), 9) == 2.5
    names = {p.name for p in PX4_PARAMS}
    for required in (
        "MAV_SYS_ID",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "COM_RC_IN_MODE",
        "NAV_DLL_ACT",
        "NAV_RCL_ACT",
        "COM_RCL_EXCEPT",
        "COM_DISARM_PRFLT",
        "MIS_TAKEOFF_ALT",
        "MPC_XY_VEL_MAX",
        "MPC_Z_VEL_MAX_UP",
        "MPC_Z_VEL_MAX_DN",
        "MPC_ACC_HOR_MAX",
        "MPC_ACC_UP_MAX",
        "MPC_ACC_DOWN_MAX",
        "MPC_TILTMAX_AIR",
        "BAT_LOW_THR",
        "BAT_CRIT_THR",
        "BAT_EMERGEN_THR",
        "COM_LOW_BAT_ACT",
        "BAT1_N_CELLS",
        "BAT1_V_CHARGED",
        "BAT1_V_EMPTY",
        "COM_DL_LOSS_T",
    ):
        assert required in names


def _snap(t: float, z: float = 0.0, soc: float = 1.0) -> VehicleSnapshot:
    return VehicleSnapshot(
        t,
        (0.0, 0.0, z),
        (0.0, 0.0, 0.0),
        (1.0, 0.0, 0.0, 0.0),
        z >= -0.02,
        BatteryState(soc=soc, voltage_v=12.0),
    )


def _cmd(ap: Autopilot, t: float, command: int, *params: float) -> int:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    out = ap.handle(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p), t)
    return next(m.result for m in out if m.get_type() == "COMMAND_ACK")


def _setpoint(ap: Autopilot, t: float) -> None:
    ap.handle(
        mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 0b100111111000, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        t,
    )


def test_offboard_needs_a_live_setpoint_and_disarm_preflight_follows_the_parameter():
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.update(0.0, _snap(0.0))
    assert _cmd(ap, 0.1, 400, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert _cmd(ap, 0.15, 176, 1, 6, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # none yet
    _setpoint(ap, 0.2)
    assert _cmd(ap, 1.25, 176, 1, 6, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # 1.05 s old
    _setpoint(ap, 1.35)  # one live setpoint is enough, as on PX4
    assert _cmd(ap, 1.45, 176, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command.pos_ned_m == (0.0, 0.0, -2.0) and ap.mode == "OFFBOARD"
    ap.update(2.0, _snap(2.0))
    assert ap.mode == "OFFBOARD"  # 0.6 s since the last setpoint: still fine
    ap.update(2.5, _snap(2.5))  # > COM_OF_LOSS_T = 1 s: failsafe
    assert ap.failsafe == "offboard" and ap.mode == "POSCTL"
    assert ap.mode_report().system_status == mavlink.MAV_STATE_CRITICAL
    assert _cmd(ap, 3.0, 176, 1, 4, 3) == mavlink.MAV_RESULT_ACCEPTED  # hold clears it
    assert ap.failsafe is None
    ap.update(10.0, _snap(10.0))
    assert ap.armed  # COM_DISARM_PRFLT = 10 s after arming at 0.1 s
    out = ap.update(10.2, _snap(10.2))
    assert not ap.armed
    assert any(m.get_type() == "STATUSTEXT" and "preflight" in m.text for m in out)


def test_flight_termination_is_accepted_only_armed_and_stops_the_motors():
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.update(0.0, _snap(0.0))
    assert _cmd(ap, 0.1, 185, 1) == mavlink.MAV_RESULT_DENIED  # disarmed: nothing to stop
    assert _cmd(ap, 0.2, 400, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert _cmd(ap, 0.3, 185, 0) == mavlink.MAV_RESULT_DENIED and ap.armed  # param1 0: no
    assert _cmd(ap, 0.4, 185, 1) == mavlink.MAV_RESULT_ACCEPTED and not ap.armed


def test_battery_thresholds_warn_then_land_per_com_low_bat_act():
    ap = Autopilot(1, (0.0, 0.0, 0.0))
    ap.params.set("COM_LOW_BAT_ACT", 2)
    ap.update(0.0, _snap(0.0))
    _cmd(ap, 0.1, 400, 1)
    _cmd(ap, 0.2, 22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    ap.update(1.0, _snap(1.0, z=-2.0))
    assert ap.in_air and ap.mode == "TAKEOFF"
    ap.update(2.0, _snap(2.0, z=-2.0, soc=0.12))
    assert ap.mode != "LAND" and ap.failsafe is None  # low: warning only
    ap.update(3.0, _snap(3.0, z=-2.0, soc=0.06))
    assert ap.mode == "LAND" and ap.failsafe == "battery"
    assert _cmd(ap, 3.1, 400, 0) == mavlink.MAV_RESULT_DENIED  # in the air
    assert _cmd(ap, 3.2, 400, 0, 21196) == mavlink.MAV_RESULT_ACCEPTED  # kill
    assert not ap.armed


def test_lipo_sags_under_load_and_counts_charge():
    pack = LipoParams()
    idle = battery_step(BatteryState(), 8.0, 1.0, pack)
    hover = battery_step(BatteryState(), 190.0, 1.0, pack)
    assert hover.voltage_v < idle.voltage_v - 0.3  # I·R sag
    assert hover.power_w == pytest.approx(190.0)
    assert hover.consumed_mah == pytest.approx(hover.current_a / 3.6, rel=1e-6)


def test_link_packet_loss_and_link_down():
    a_port, b_port = free_udp_ports(2)
    a = MavlinkLink(1, 1, a_port, b_port)
    b = MavlinkLink(2, 1, b_port, a_port)
    try:
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3)
        a.condition = LinkCondition(loss_pct=50.0)
        for _ in range(400):
            a.send(hb, 0.0)
        got = len(b.receive(0.0))
        assert 140 < got < 260
        a.condition = LinkCondition(down=True)
        for _ in range(50):
            a.send(hb, 0.0)
        assert b.receive(0.0) == []
        a.condition = LinkCondition(latency_ms=100.0)
        a.send(hb, 0.0)
        a.flush(0.05)
        assert b.receive(0.05) == []
        a.flush(0.11)
        msgs = b.receive(0.11)
        assert len(msgs) == 1 and msgs[0].get_srcSystem() == 1
    finally:
        a.close()
        b.close()


def test_free_ports_are_distinct_bindable_and_outside_the_ephemeral_range():
    """A port handed out by the kernel to another process's port-0 bind meanwhile was a test
    failure ("held by another process (released since)"): free ports come from below it."""
    lo, hi = FREE_PORT_RANGE
    ephemeral_lo = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    assert hi <= ephemeral_lo
    ports = free_udp_ports(12)
    assert len(set(ports)) == 12 and all(lo <= p < hi for p in ports)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in ports]
    try:
        for s, p in zip(socks, ports, strict=True):
            s.bind(("127.0.0.1", p))
    finally:
        for s in socks:
            s.close()


def _draw_ports(count: int) -> list[int]:
    return free_udp_ports(count)


def test_ports_drawn_together_by_many_processes_are_never_shared():
    """Two mocks started together drew their ports before either was bound (a mock's
    ground-station ports stay unbound until the ground station connects): a drawn port is
    promised, so 16 processes drawing 40 ports each at once get 640 distinct ports (unpromised,
    random draws from the range would share one with a probability of about 1 − 10⁻⁷)."""
    with concurrent.futures.ProcessPoolExecutor(8) as pool:
        drawn = list(pool.map(_draw_ports, [40] * 16))
    ports = [p for d in drawn for p in d]
    assert len(set(ports)) == len(ports) == 640


def test_ports_are_still_drawn_where_no_promise_can_be_kept(tmp_path, monkeypatch, caplog):
    """A temporary directory that cannot hold the promises (here: a file) costs the promise,
    said in a warning, not the mock."""
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    monkeypatch.setattr("tempfile.gettempdir", lambda: str(not_a_dir))
    with caplog.at_level("WARNING", logger="groundstation.mock.link"):
        ports = free_udp_ports(6)
    assert len(set(ports)) == 6 and all(udp_port_free(p) for p in ports)
    assert "drawing unpromised" in caplog.text and str(not_a_dir) in caplog.text
