"""The mock's world without its transport: messages in and out per vehicle, physics steps,
and faults applied through any link that has a `condition`."""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from groundstation.mock.faults import parse_fault
from groundstation.mock.link import LinkCondition
from groundstation.mock.world import MockWorld, WorldConfig


@dataclass
class Link:
    condition: LinkCondition = field(default_factory=LinkCondition)


def _world(*faults: str) -> tuple[MockWorld, list[Link], Link]:
    world = MockWorld(WorldConfig((1, 2, 3, 4), faults=tuple(parse_fault(f) for f in faults)))
    links, payload = [Link() for _ in range(4)], Link()
    world.attach_links(links, payload)
    return world, links, payload


def _arm(world: MockWorld, i: int, arm: bool) -> int:
    cmd = mavlink.MAVLink_command_long_message(
        i + 1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, float(arm), 0, 0, 0, 0, 0, 0
    )
    acks = [m for m in world.handle(i, cmd) if m.get_type() == "COMMAND_ACK"]
    return acks[0].result


def test_telemetry_comes_due_on_the_worlds_clock():
    world, _, _ = _world()
    first = {m.get_type() for m in world.telemetry(0)}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "BATTERY_STATUS", "SYS_STATUS"} <= first
    assert world.step_until(0.1 + 1e-9, max_steps=1000) == 50  # 2 ms steps, float sums
    assert abs(world.sim_s - 0.1) < 1e-9
    again = [m.get_type() for m in world.telemetry(0)]
    assert "LOCAL_POSITION_NED" in again and "HEARTBEAT" not in again  # 50 Hz, 1 Hz


def test_link_faults_act_on_the_attached_links_and_the_payloads():
    world, links, payload = _world(
        "link-loss:vehicle=2,at=0.05,duration=0.1", "latency:vehicle=100,value=30"
    )
    world.apply_faults()
    assert not links[1].condition.down and payload.condition.latency_ms == 30.0
    world.step_until(0.06, max_steps=1000)
    world.apply_faults()
    assert links[1].condition.down and not links[0].condition.down
    world.step_until(0.2, max_steps=1000)
    world.apply_faults()
    assert not links[1].condition.down
    assert world.truth()["vehicles"][1]["link_down"] is False


def test_arm_and_disarm_refusals_come_from_the_fault_schedule():
    world, _, _ = _world("arm-refuse:vehicle=1,duration=0.1", "disarm-refuse:vehicle=2")
    world.apply_faults()
    world.telemetry(0), world.telemetry(1)
    assert _arm(world, 0, True) == mavlink.MAV_RESULT_DENIED
    assert _arm(world, 1, True) == mavlink.MAV_RESULT_ACCEPTED
    assert _arm(world, 1, False) == mavlink.MAV_RESULT_DENIED  # on the ground, refused
    kill = mavlink.MAVLink_command_long_message(
        2, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0
    )
    world.handle(1, kill)
    assert not world.autopilots[1].armed  # the kill still disarms
    world.step_until(0.2, max_steps=1000)
    world.apply_faults()
    assert _arm(world, 0, True) == mavlink.MAV_RESULT_ACCEPTED  # the refusal has ended
