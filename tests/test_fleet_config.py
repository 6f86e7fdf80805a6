"""Fleet files and the firmware parameter files they point to."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from groundstation.fleet.config import FleetConfigError, load_fleet, parse_fleet
from groundstation.paramfile import read_params_file

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"


def _doc() -> dict:
    return tomllib.loads(FLEET.read_text())


def test_default_fleet_is_px4_sitl():
    fleet = load_fleet(FLEET)
    assert [v.cable for v in fleet.vehicles] == [1, 2, 3, 4]
    assert [v.system_id for v in fleet.vehicles] == [1, 2, 3, 4]
    assert [v.url for v in fleet.vehicles] == [f"udpin://0.0.0.0:{14540 + i}" for i in range(4)]
    assert fleet.payload.system_id not in (1, 2, 3, 4)


def test_params_files_match_slots_and_limits():
    fleet = load_fleet(FLEET)
    names = None
    for slot in fleet.vehicles:
        entries = {e.name: e for e in read_params_file(slot.params_path)}
        assert entries["MAV_SYS_ID"].value == slot.system_id
        assert {e.vehicle_id for e in entries.values()} == {slot.system_id}
        # the offboard-loss failsafe must descend in step with the runner's SAFETY descent
        assert entries["COM_OBL_RC_ACT"].value == 4  # Land
        assert entries["COM_OF_LOSS_T"].matches(fleet.limits.offboard_loss_timeout_s)
        assert entries["MPC_LAND_SPEED"].matches(fleet.limits.descent_speed_mps)
        assert entries["BAT_CRIT_THR"].matches(fleet.limits.battery_critical_frac)
        assert all(e.comment for e in entries.values()), "every parameter is documented"
        names = names or set(entries)
        assert set(entries) == names


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["vehicles"][1].update(system_id=1), "must be distinct"),
        (lambda d: d["payload"].update(system_id=3), "must be distinct"),
        (lambda d: d["vehicles"].pop(), "each needs exactly one vehicle"),
        (lambda d: d["vehicles"][2].update(cable=2), "each needs exactly one vehicle"),
        (lambda d: d["vehicles"][0].update(url="http://x"), "vehicles[0].url"),
        (lambda d: d["vehicles"][0].update(system_id=300), "allowed 1..255"),
        (lambda d: d["vehicles"][0].update(params="nope.params"), "no such file"),
        (lambda d: d["limits"].update(link_timeout_s=-1), "link_timeout_s"),
        (lambda d: d["limits"].update(warp=1), "unknown limits"),
        (lambda d: d["limits"].update(gamepad_timeout_s=0.02), "gamepad_timeout_s = 0.02: allowed"),
        (lambda d: d["payload"].update(model={"cable_length_m": 0}), "cable_length_m"),
        (lambda d: d.pop("payload"), "missing table [payload]"),
    ],
)
def test_bad_fleet_files_are_refused_with_the_field(edit, message):
    doc = _doc()
    edit(doc)
    with pytest.raises(FleetConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_fleet(doc, "fleet.toml", FLEET.parent)


def test_model_overrides_reach_the_config():
    doc = _doc()
    doc["payload"]["model"] = {"mass_kg": 1.0}
    assert parse_fleet(doc, "f", FLEET.parent).model.mass_kg == 1.0
