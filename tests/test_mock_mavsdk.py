"""The real mavsdk 4.x against the mock (subprocess), plus pymavlink listening in.

One flight, once: connect to four vehicles and the payload through one Mavsdk; telemetry,
parameters, a refused arm, arm, take-off, offboard refused before a stream, offboard with
a stream, the offboard-loss failsafe (a pymavlink client streams and stops), land, disarm
and kill.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    OffboardAsync,
    OffboardError,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.process import MockProcess

pytestmark = pytest.mark.timeout(120)


async def wait_until(predicate, timeout_s: float, what: str, period_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(period_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


async def first(agen, accept, timeout_s: float):
    async def run():
        async for item in agen:
            if accept(item):
                return item

    return await asyncio.wait_for(run(), timeout_s)


class Listener:
    """A pymavlink client on one vehicle's listen port, counting what it hears."""

    def __init__(self, port: int, sysid: int = 245) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190, dialect="common"
        )
        self.counts: dict[str, int] = {}
        self.heartbeats: list = []
        self.texts: list[str] = []
        self.acks: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Listener:
        self._thread.start()
        return self

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                next_hb = time.monotonic() + 0.5
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if kind == "HEARTBEAT":
                self.heartbeats.append(msg)
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind == "COMMAND_ACK":
                self.acks.append(msg)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()


def stream_setpoints(conn, target_sysid: int, pos_ned, seconds: float, rate_hz: float):
    """Send SET_POSITION_TARGET_LOCAL_NED (position + velocity) at `rate_hz`."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        conn.mav.set_position_target_local_ned_send(
            0,
            target_sysid,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            0b100111111000,
            *pos_ned,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        time.sleep(1.0 / rate_hz)


@pytest.fixture
def mock_process():
    with MockProcess(n_vehicles=4) as proc:
        yield proc


@pytest.mark.wall_s(27)
async def test_mavsdk_flight_against_the_mock(mock_process):
    loop = asyncio.get_running_loop()
    loop.set_default_executor(ThreadPoolExecutor(max_workers=32))
    ports = mock_process.ports
    listener = Listener(ports.listen_ports[0]).start()  # second, independent client
    offboard_client = Listener(ports.listen_ports[3], sysid=246).start()
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for url in ports.urls():
            await mav.add_any_connection(url)

        async def all_five():
            systems = {await s.get_system_id(): s for s in await mav.get_systems()}
            return systems if {1, 2, 3, 4, 100} <= set(systems) else None

        by_id = await wait_until(all_five, 10, "four vehicles and the payload")
        # The two listeners' GCS heartbeats come through too: a vehicle's link forwards
        # what one client sends to the others, as PX4's links do.
        assert set(by_id) <= {1, 2, 3, 4, 100, 245, 246}
        assert not await by_id[100].has_autopilot()
        ids = [1, 2, 3, 4]
        tel = {i: TelemetryAsync(by_id[i]) for i in ids}
        act = {i: ActionAsync(by_id[i]) for i in ids}
        off = {i: OffboardAsync(by_id[i]) for i in ids}
        par = {i: ParamAsync(by_id[i]) for i in ids}
        texts: dict[int, list[str]] = {i: [] for i in ids}

        async def collect(i):
            async for st in tel[i].subscribe_status_text():
                texts[i].append(st.text)

        collectors = [asyncio.create_task(collect(i)) for i in ids]

        # --- telemetry: battery, position, mode, armed, health
        for i in ids:
            b = await first(
                tel[i].subscribe_battery(),
                lambda b: math.isfinite(b.voltage_v) and math.isfinite(b.current_battery_a),
                5,
            )
            assert 11.5 < b.voltage_v < 12.7
            assert 0 <= b.current_battery_a < 2.0  # disarmed: avionics only
            assert b.remaining_percent > 95
            h = await first(tel[i].subscribe_health(), lambda h: h.is_armable, 5)
            assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
            # As on PX4, the local frame starts where the vehicle stands; GPS_GLOBAL_ORIGIN
            # says where that is (the vehicles stand 1.4 m off the payload's origin).
            pv = await first(tel[i].subscribe_position_velocity_ned(), lambda p: True, 5)
            assert max(abs(pv.position.north_m), abs(pv.position.east_m)) < 0.02
            assert abs(pv.position.down_m) < 0.05
            origin = await tel[i].get_gps_global_origin()
            start = GeoOrigin().to_local(
                origin.latitude_deg, origin.longitude_deg, origin.altitude_m
            )
            assert math.hypot(start[0], start[1]) > 1.0 and abs(start[2]) < 0.05
            assert await tel[i].flight_mode() == FlightMode.HOLD
            assert not await tel[i].armed()
        odo = await first(TelemetryAsync(by_id[100]).subscribe_odometry(), lambda o: True, 5)
        assert -0.25 < odo.position_body.z_m < -0.1  # the payload rests on the ground

        # --- parameters: int32 bytewise, float, set and read back
        for i in ids:
            assert await par[i].get_param_int("MAV_SYS_ID") == i
        assert await par[1].get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        await par[2].set_param_int("COM_RCL_EXCEPT", 4)
        assert await par[2].get_param_int("COM_RCL_EXCEPT") == 4
        await par[1].set_param_float("COM_DISARM_LAND", -1.0)  # vehicle 1: disarm by hand
        assert await par[1].get_param_float("COM_DISARM_LAND") == pytest.approx(-1.0)

        # --- refused arm with its reason
        mock_process.inject("arm-refuse:vehicle=4,duration=1")
        await asyncio.sleep(0.1)
        with pytest.raises(ActionError):
            await act[4].arm()
        await wait_until(
            lambda: _async(any("Arming denied" in t for t in texts[4])),
            3,
            "the arming-denied STATUSTEXT",
        )
        assert mock_process.truth()["vehicles"][3]["armed"] is False

        # --- arm and take off (the refusal has expired for vehicle 4)
        await wait_until(
            lambda: _async(not mock_process.truth()["faults_active"]),
            3,
            "the arming refusal to expire",
        )
        for i in ids:
            await act[i].arm()
        await wait_until(
            lambda: _async(
                all(any("Armed by external command" in t for t in texts[i]) for i in ids)
            ),
            3,
            "armed texts",
        )
        # offboard refused before any setpoint; accepted at once after one, as PX4 does
        with pytest.raises(OffboardError):
            await off[3].start()
        await off[3].set_position_ned(PositionNedYaw(0.0, 0.0, -1.0, 0.0))
        await off[3].start()
        await off[3].stop()
        for i in ids:
            await act[i].takeoff()

        async def all_up():
            t = mock_process.truth()
            return all(v["pos_ned_m"][2] < -2.3 for v in t["vehicles"]) and t

        up = await wait_until(all_up, 12, "all four at take-off altitude")
        await wait_until(
            lambda: _async(mock_process.truth()["payload"]["pos_ned_m"][2] < -0.3),
            10,
            "the payload lifted on four cables",
        )
        assert all(v["in_air"] and v["armed"] for v in up["vehicles"])
        assert await tel[1].in_air()

        # --- offboard with streamed setpoints on vehicles 1-3
        for i in (1, 2, 3):
            p = (0.0, 0.0, -2.8)  # above where it took off, in its own frame
            await off[i].set_position_velocity_acceleration_ned(
                PositionNedYaw(p[0], p[1], p[2], 0.0),
                VelocityNedYaw(0, 0, 0, 0),
                AccelerationNed(0, 0, 0),
            )
        await asyncio.sleep(1.2)
        for i in (1, 2, 3):
            await off[i].start()
        await wait_until(
            lambda: _async(
                all(v["mode"] == "OFFBOARD" for v in mock_process.truth()["vehicles"][:3])
            ),
            3,
            "OFFBOARD on vehicles 1-3",
        )
        assert (
            await first(tel[1].subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 3)
            == FlightMode.OFFBOARD
        )

        # --- vehicle 4: pymavlink streams, takes OFFBOARD, stops: offboard-loss failsafe
        p4 = (0.0, 0.0, -2.8)
        conn = offboard_client.conn
        await loop.run_in_executor(None, stream_setpoints, conn, 4, p4, 1.3, 10.0)
        conn.mav.command_long_send(4, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        await loop.run_in_executor(None, stream_setpoints, conn, 4, p4, 0.3, 10.0)
        assert any(
            a.command == mavlink.MAV_CMD_DO_SET_MODE and a.result == mavlink.MAV_RESULT_ACCEPTED
            for a in offboard_client.acks
        )
        # timed in the mock's clock, its simulated time, as its PX4 rules are: from the last
        # setpoint it took (the stream sleeps a period after its last send)
        seen_s: list[float] = []

        async def failsafe():
            truth = mock_process.truth()
            seen_s.append(truth["time_s"])
            v = truth["vehicles"][3]
            return v["failsafe"] == "offboard" and v["mode"] == "POSCTL" and v

        v4 = await wait_until(failsafe, 3, "the offboard-loss failsafe on vehicle 4")
        lost_after_s = seen_s[-1] - v4["last_setpoint_s"]
        assert 1.0 < lost_after_s < 2.5, (v4["last_setpoint_s"], seen_s)  # COM_OF_LOSS_T = 1 s
        await wait_until(
            lambda: _async("Failsafe activated" in offboard_client.texts), 2, "Failsafe activated"
        )
        hb = await wait_until(
            lambda: _async(
                next(
                    (
                        h
                        for h in reversed(offboard_client.heartbeats)
                        if h.system_status == mavlink.MAV_STATE_CRITICAL
                    ),
                    None,
                )
            ),
            2,
            "a CRITICAL heartbeat",
        )
        assert (hb.custom_mode >> 16) & 0xFF == 3  # POSCTL
        assert (
            await first(tel[4].subscribe_flight_mode(), lambda m: m == FlightMode.POSCTL, 3)
            == FlightMode.POSCTL
        )

        # --- payload in the air on four taut cables, power well above disarmed
        t = mock_process.truth()
        assert t["payload"]["pos_ned_m"][2] < -0.25  # resting CM at -0.16: lifted off
        assert all(1.0 < v["tension_n"] < 5.0 for v in t["vehicles"])
        assert all(150 < v["power_w"] < 260 for v in t["vehicles"])

        # --- land 1-3 (offboard stop first), kill 4 in the air, disarm 1 by hand
        for i in (1, 2, 3):
            await off[i].stop()
            await act[i].land()
        await act[4].kill()
        assert mock_process.truth()["vehicles"][3]["armed"] is False

        async def landed():
            vs = mock_process.truth()["vehicles"][:3]
            return all(not v["in_air"] for v in vs) and vs

        await wait_until(landed, 15, "vehicles 1-3 landed")
        await act[1].disarm()
        await wait_until(
            lambda: _async(not any(v["armed"] for v in mock_process.truth()["vehicles"])),
            4,
            "everyone disarmed (2 and 3 by landing)",
        )
        reasons = [v["disarm_reason"] for v in mock_process.truth()["vehicles"]]
        assert reasons[1:3] == ["Disarmed by landing"] * 2  # 2 and 3 disarmed themselves
        assert reasons[3] == "Disarmed by external command (kill)"
        # ... and said so over MAVLink (one STATUSTEXT each: under load one may be lost)
        assert any("Disarmed by landing" in t for t in texts[2] + texts[3])
        assert not await first(tel[1].subscribe_armed(), lambda a: not a, 3)
        for c in collectors:
            c.cancel()
    finally:
        mav.destroy()
        listener.stop()
        offboard_client.stop()
    # the independent pymavlink client heard vehicle 1 all along
    assert listener.counts.get("HEARTBEAT", 0) >= 10
    assert listener.counts.get("LOCAL_POSITION_NED", 0) >= 300
    assert listener.counts.get("BATTERY_STATUS", 0) >= 10
    # ... and no other autopilot: what else came through is the GCS clients' heartbeats,
    # forwarded by vehicle 1's link as PX4's links forward them
    autopilots = {h.get_srcSystem() for h in listener.heartbeats if h.type != mavlink.MAV_TYPE_GCS}
    assert autopilots == {1}, autopilots


async def _async(value):
    return value
