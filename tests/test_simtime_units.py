"""The simulated-time harness's parts: the virtual-time loop, the in-process link, the
ground station's reading of the autopilot's messages, and the fleet protocol both fleets
satisfy. Readers are fed generated input."""

from __future__ import annotations

import asyncio
import inspect
import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.config import VehicleSlot
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.protocol import FleetProtocol, PayloadProtocol, VehicleProtocol
from groundstation.fleet.vehicle import PayloadLink, VehicleLink
from groundstation.mock.link import LinkCondition
from groundstation.simtime.fleet import SimFleet
from groundstation.simtime.loop import UTC_AT_ZERO_NS, VirtualClock, VirtualTimeLoop
from groundstation.simtime.transport import ONE_WAY_LATENCY_S, InProcessLink
from groundstation.simtime.vehicle import FLIGHT_MODES, SimPayloadLink, SimVehicleLink


def _run(coro):
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(coro)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 1e4, allow_nan=False), min_size=1, max_size=20))
def test_sleeps_wake_at_their_virtual_time_in_order(durations_s):
    async def main():
        loop = asyncio.get_running_loop()
        woke: list[tuple[float, int]] = []

        async def sleeper(k: int, d: float) -> None:
            await asyncio.sleep(d)
            woke.append((loop.time(), k))

        await asyncio.gather(*(sleeper(k, d) for k, d in enumerate(durations_s)))
        return woke

    woke = _run(main())
    assert [t for t, _ in woke] == sorted(t for t, _ in woke)
    for t, k in woke:
        assert t == pytest.approx(durations_s[k], abs=1e-9)


def test_work_in_a_thread_holds_virtual_time_still():
    async def main():
        loop = asyncio.get_running_loop()
        sleeper = asyncio.create_task(asyncio.sleep(0.001))
        await asyncio.to_thread(time.sleep, 0.05)  # 50 ms of wall time in a thread
        held = (loop.time(), sleeper.done())
        await sleeper
        return held, loop.time()

    (held_s, sleeper_done), after_s = _run(main())
    assert held_s == 0.0 and not sleeper_done
    assert after_s == pytest.approx(0.001)


def test_timeouts_are_virtual_and_utc_is_fixed():
    async def main():
        loop = asyncio.get_running_loop()
        clock = VirtualClock(loop)
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.sleep(3600.0), 2.5)
        await clock.sleep(0.5)
        return clock.now_s(), clock.utc_ns()

    now_s, utc_ns = _run(main())
    assert now_s == pytest.approx(3.0)
    assert utc_ns == UTC_AT_ZERO_NS + 3_000_000_000


@settings(max_examples=30, deadline=None)
@given(
    latency_ms=st.floats(0.0, 2000.0),
    loss_pct=st.floats(0.0, 100.0),
    seed=st.integers(0, 2**16),
)
def test_the_in_process_link_delays_and_drops_by_its_condition_and_seed(latency_ms, loss_pct, seed):
    def run() -> tuple[list[float], int]:
        link = InProcessLink(seed)
        link.condition = LinkCondition(loss_pct=loss_pct, latency_ms=latency_ms)
        for k in range(200):
            link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, k, 3, 3), k * 0.01)
        arrived = []
        for k in range(1000):
            now = k * 0.01
            arrived += [(now, m.custom_mode) for m in link.deliver(now)]
        return arrived, link.dropped

    arrived, dropped = run()
    assert run() == (arrived, dropped)  # the same seed, the same draws
    assert len(arrived) + dropped == 200
    delay_s = ONE_WAY_LATENCY_S + latency_ms / 1000.0
    for now, k in arrived:
        # the link sums (now + 1 ms) + latency: a few ulps from k·0.01 + delay_s either way
        assert k * 0.01 + delay_s - 1e-9 <= now <= k * 0.01 + delay_s + 0.01 + 1e-9


def test_a_link_down_drops_both_ways():
    link = InProcessLink(0)
    link.condition = LinkCondition(down=True)
    link.post(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 0.0)
    link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), 0.0)
    assert link.receive(1.0) == [] and link.deliver(1.0) == [] and link.dropped == 2


def _wire(msg):
    """`msg` as it comes off a wire: packed by a vehicle, parsed back."""
    data = msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    return mavlink.MAVLink(None).parse_buffer(data)[0]


SLOT = VehicleSlot(1, "sim://vehicle1", 1)


@settings(max_examples=100, deadline=None)
@given(
    base_mode=st.integers(0, 255),
    main=st.integers(0, 255),
    sub=st.integers(0, 255),
    landed=st.integers(0, 4),
    cells_mv=st.lists(st.integers(0, 0xFFFF), min_size=10, max_size=10),
    current_ca=st.integers(-1, 32767),
    remaining=st.integers(-1, 100),
    now_s=st.floats(0.0, 1e5),
)
def test_telemetry_reads_the_autopilots_messages_as_mavsdk_does(
    base_mode, main, sub, landed, cells_mv, current_ca, remaining, now_s
):
    link = SimVehicleLink(SLOT, InProcessLink(0), VirtualClock(VirtualTimeLoop()))
    msgs = [
        mavlink.MAVLink_heartbeat_message(2, 12, base_mode, (main << 16) | (sub << 24), 4, 3),
        mavlink.MAVLink_extended_sys_state_message(0, landed),
        mavlink.MAVLink_battery_status_message(
            0, 0, 1, 32767, cells_mv, current_ca, 0, 0, remaining, 0, 0, [0] * 4
        ),
        mavlink.MAVLink_local_position_ned_message(0, 1.0, -2.0, -3.0, 0.5, 0.0, -0.25),
    ]
    for m in msgs:
        link.on_message(_wire(m), now_s)
    link.set_frame_offset((10.0, 20.0, 0.0))
    t = link.telemetry(now_s + 0.2, 0.5)
    assert t.armed == bool(base_mode & 128)
    assert t.flight_mode == FLIGHT_MODES.get((main, sub), "UNKNOWN")
    assert t.in_air == (landed not in (0, 1))
    assert t.battery_voltage_v == pytest.approx(sum(c for c in cells_mv if c != 0xFFFF) / 1000)
    assert t.battery_current_a == (-1.0 if current_ca == -1 else current_ca / 100.0)
    assert t.battery_remaining_frac == remaining / 100.0
    assert t.pos_ned_m == (11.0, 18.0, -3.0) and t.vel_ned_mps == (0.5, 0.0, -0.25)
    assert t.link_alive and t.heard_age_s == pytest.approx(0.2)
    assert t.position_age_s == pytest.approx(0.2) and t.battery_age_s == pytest.approx(0.2)
    assert link.heard_s == now_s
    silent = link.telemetry(now_s + 0.6, 0.5)
    assert not silent.link_alive


def test_health_comes_from_sys_status_and_the_position_messages():
    link = SimVehicleLink(SLOT, InProcessLink(0), VirtualClock(VirtualTimeLoop()))
    gyro, prearm = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink.MAV_SYS_STATUS_PREARM_CHECK
    status = mavlink.MAVLink_sys_status_message(
        gyro | prearm, gyro | prearm, prearm, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    link.on_message(_wire(status), 0.0)
    t = link.telemetry(0.0, 0.5)
    assert t.armable
    assert t.health_missing == (
        "gyro calibration",
        "local position",
        "global position",
        "home position",
    )


def _members(protocol) -> list[str]:
    """The protocol's own methods and properties, then its data members."""
    return [n for n in vars(protocol) if not n.startswith("_")] + list(protocol.__annotations__)


@pytest.mark.parametrize(
    ("protocol", "classes"),
    [
        (VehicleProtocol, (VehicleLink, SimVehicleLink)),
        (PayloadProtocol, (PayloadLink, SimPayloadLink)),
        (FleetProtocol, (Fleet, SimFleet)),
    ],
)
def test_both_fleets_have_the_protocols_methods_with_their_signatures(protocol, classes):
    for cls in classes:
        for name in _members(protocol):
            want = inspect.getattr_static(protocol, name, None)
            if not callable(want):  # a data member or a property
                continue
            got = getattr(cls, name, None)
            assert got is not None, f"{cls.__name__}.{name} missing"
            assert inspect.iscoroutinefunction(got) == inspect.iscoroutinefunction(want), name
            params = list(inspect.signature(want).parameters)
            assert list(inspect.signature(got).parameters)[: len(params)] == params, name


def test_both_fleets_are_instances_of_the_fleet_protocol():
    from groundstation.simtime.flight import load_inputs, world_for
    from tests.simtime_support import FLEET, PLAN

    config, _ = load_inputs(FLEET, PLAN)
    real = Fleet(config, None, (), None, None, None)
    sim = SimFleet(config, world_for(config), VirtualClock(VirtualTimeLoop()))
    assert isinstance(real, FleetProtocol) and isinstance(sim, FleetProtocol)
    assert all(isinstance(v, VehicleProtocol) for v in sim.vehicles)
    assert isinstance(sim.payload, PayloadProtocol)
    assert math.isinf(sim.vehicles[0].heard_s)
