"""The landing's two ways out, in simulated time, in one flight of the default script:
vehicle 3 refuses to disarm on the ground for a while (the mock's disarm-refuse fault, from
LANDING for 9.3 s: past its touchdown, short of PX4's own auto-disarm COM_DISARM_LAND after
it), and vehicle 4's land detector takes 15 s (LNDMC_TRIG_TIME 5 s, tripled as PX4 does with
a distance sensor), so it is still "in the air" 10 s after the descent reached the ground.

The runner says the refusal once and retries every second until the disarm is accepted; it
hands vehicle 4 to PX4's Land (no more setpoints to it) and disarms it once PX4 says it has
landed; the flight ends LANDED, ok.

In a second flight the ground station's process stalls for 3 s on the ground, before the
disarms: every link then looks silent for longer than COM_OF_LOSS_T. That silence is the
stall's, not the links': no vehicle is given up, each is disarmed, and only then is the
flight over.
"""

from __future__ import annotations

import pytest

from groundstation.mission.machine import State
from groundstation.simtime.flight import Stall
from tests.simtime_support import (
    assert_all_down_and_disarmed,
    events,
    first_event,
    fly,
    ticks,
    transitions,
)

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

REFUSAL_S = 9.3
DISARM_RETRY_S = 1.0  # RunnerConfig.disarm_retry_s
LAND_ESCALATION_S = 10.0  # RunnerConfig.land_escalation_s


@pytest.fixture(scope="module")
def flight():
    return fly(
        faults=[f"disarm-refuse:vehicle=3,at=LANDING,duration={REFUSAL_S}"],
        vehicle_params={4: {"LNDMC_TRIG_TIME": 5.0}},
    )


def test_the_flight_still_lands_through_landing(flight):
    assert flight.result.ok and flight.result.reason == "landed", flight.result
    assert transitions(flight.records)[-2:] == [State.LANDING, State.GROUND]
    assert_all_down_and_disarmed(flight.truth)


def test_a_refused_disarm_is_said_once_and_retried_until_accepted(flight):
    landing = first_event(flight.records, "HOVER → LANDING")
    refused = events(flight.records, containing="vehicle3: disarm refused")
    assert len(refused) == 1 and not refused[0].ok
    assert f"retrying every {DISARM_RETRY_S:g} s" in refused[0].text
    assert "COMMAND_DENIED" in refused[0].text and "Disarming denied" in refused[0].text
    disarmed = first_event(flight.records, "vehicle3: disarmed on the ground")
    fault_end_s = landing.t_mono_s + REFUSAL_S
    assert refused[0].t_mono_s < fault_end_s < disarmed.t_mono_s
    retries = (disarmed.t_mono_s - refused[0].t_mono_s) / DISARM_RETRY_S
    assert retries == pytest.approx(round(retries), abs=0.02) and retries >= 1  # on its period
    assert flight.truth["vehicles"][2]["disarm_reason"] == "Disarmed by external command"


def test_a_vehicle_still_in_the_air_is_handed_to_px4s_land(flight):
    handed = first_event(flight.records, "vehicle4: still in the air")
    assert not handed.ok and "handing it to PX4's Land" in handed.text
    late_s = float(handed.text.split("air ")[1].split(" s")[0])
    assert LAND_ESCALATION_S <= late_s <= LAND_ESCALATION_S + 0.1
    in_land = first_event(flight.records, "vehicle4: in PX4's Land")
    assert 0.0 < in_land.t_mono_s - handed.t_mono_s < 0.05  # NAV_LAND ACKed
    disarmed = first_event(flight.records, "vehicle4: disarmed on the ground")
    landed = first_event(flight.records, "LANDED from runner")
    assert in_land.t_mono_s < disarmed.t_mono_s <= landed.t_mono_s
    v4 = flight.truth["vehicles"][3]
    assert v4["mode"] == "LAND" and v4["disarm_reason"] == "Disarmed by external command"
    # no setpoint went to it after the hand-over; the others had theirs to the end
    assert v4["last_setpoint_s"] <= handed.t_mono_s + 0.01
    assert all(v["last_setpoint_s"] > disarmed.t_mono_s for v in flight.truth["vehicles"][:3])
    others = [v for k, v in enumerate(flight.truth["vehicles"]) if k != 3]
    assert all(v["mode"] != "LAND" for v in others)


STALL_S = 3.0
STALL_AFTER_S = 7.0  # into LANDING: the vehicles on the ground, not yet disarmed (8.5 s)


@pytest.fixture(scope="module")
def stalled():
    return fly(externals=[Stall(State.LANDING, STALL_AFTER_S, STALL_S)])


def test_a_stall_of_this_process_gives_no_vehicle_up(stalled):
    result = stalled.result
    assert result.final_state is State.GROUND and result.unreachable == (), result
    assert events(stalled.records, containing="RUNNER_STALLED"), "the stall was not said"
    landed = first_event(stalled.records, "LANDED from runner")
    for k in range(1, 5):
        disarmed = first_event(stalled.records, f"vehicle{k}: disarmed on the ground")
        assert disarmed.t_mono_s < landed.t_mono_s
    last = ticks(stalled.records)[-1].snapshot
    assert not any(v.armed for v in last.vehicles)  # what the flight's log ends with
    assert_all_down_and_disarmed(stalled.truth)
