"""Flight logs are valid against the schemas their channels declare.

One mock flight through every state (GROUND, TAKE_OFF, HOVER, FOLLOW_TRAJ, HOVER, LANDING,
then SAFETY when the payload's link is cut while landing, and GROUND) is flown once through
`groundstation fly --headless --mock`; every message of every channel of its log is checked
(tests/log_validation.py). The recorder's own conversions are checked on generated input.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import foxglove.messages as fm
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from groundstation.cli import main as groundstation_main
from groundstation.flightlog import FlightMetadata, FlightRecorder, read_flight
from groundstation.flightlog import scene as sc
from groundstation.flightlog import schemas as s
from tests.log_validation import check_log

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
EVERY_STATE_SCRIPT = """\
TAKE_OFF
wait HOVER
sleep 1
FOLLOW
wait FOLLOW_TRAJ
wait HOVER
sleep 0.5
LAND
wait LANDING
wait GROUND
"""
PAYLOAD_CUT_WHILE_LANDING = "link-loss:vehicle=100,at=LANDING+1"
META = FlightMetadata("m", "c", "0" * 16, (1, 2, 3, 4))


@pytest.fixture(scope="module")
def every_state_flight(tmp_path_factory):
    """(exit code, log path) of the one flight."""
    tmp = tmp_path_factory.mktemp("every_state")
    script = tmp / "every_state.txt"
    script.write_text(EVERY_STATE_SCRIPT)
    args = [
        "fly",
        "--headless",
        "--mock",
        "--plan",
        str(PLAN),
        "--log-dir",
        str(tmp / "logs"),
        "--script",
        str(script),
        "--mock-fault",
        PAYLOAD_CUT_WHILE_LANDING,
    ]
    rc = groundstation_main(args)
    (log,) = (tmp / "logs").glob("*.mcap")
    return rc, log


@pytest.mark.timeout(180)
def test_the_flight_visits_every_state(every_state_flight):
    rc, path = every_state_flight
    log = read_flight(path)
    assert rc == 1  # ended in SAFETY
    assert log.complete
    assert [e.fields["to_state"] for e in log.transitions] == [
        "TAKE_OFF",
        "HOVER",
        "FOLLOW_TRAJ",
        "HOVER",
        "LANDING",
        "SAFETY",
        "GROUND",
    ]
    assert any(a.fields["monitor"] == "PAYLOAD_STALE" for a in log.alarms)


def test_every_message_of_every_channel_is_valid(every_state_flight):
    _, path = every_state_flight
    check = check_log(path)
    print(check.summary())
    assert check.invalid == 0, check.summary()
    declared = _declared_topics(path)
    assert set(check.messages) == declared, (
        f"channels without messages: {declared - set(check.messages)}"
    )


def test_reference_is_null_exactly_while_no_controller_runs(every_state_flight):
    """The README's table: `reference` null in GROUND, TAKE_OFF, LANDING and SAFETY, an
    object in HOVER and FOLLOW_TRAJ. A tick stamps its snapshot before it handles the
    commands that change the state, so the ticks within one period of a transition are
    left out."""
    _, path = every_state_flight
    log = read_flight(path)
    changes = [(e.utc_ns, e.fields["to_state"]) for e in log.transitions]
    period_ns = 1e9 / log.metadata.control_rate_hz
    null_in: dict[str, set[bool]] = {}
    for t, ref in zip(log.payload.utc_ns, log.payload.reference, strict=True):
        if any(abs(t - tc) < period_ns for tc, _ in changes):
            continue
        state = next((st for tc, st in reversed(changes) if tc <= t), "GROUND")
        null_in.setdefault(state, set()).add(bool(np.isnan(ref).all()))
    assert null_in == {
        "GROUND": {True},
        "TAKE_OFF": {True},
        "LANDING": {True},
        "SAFETY": {True},
        "HOVER": {False},
        "FOLLOW_TRAJ": {False},
    }
    assert not np.isnan(log.payload.state).any()  # the mock's estimate is there from the start


def _declared_topics(path) -> set[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic for c in summary.channels.values()}


def test_the_check_names_channel_field_and_count(tmp_path):
    """A log with bad messages: each failing field is one line with its count."""
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(s.BATTERY, "jsonschema", s.schema_bytes(s.BATTERY))
        cid = w.register_channel("/vehicle/0/battery", "json", sid)
        good = {
            "timestamp": {"sec": 1, "nsec": 0},
            "slot": 0,
            "sysid": 1,
            "voltage_v": 16.0,
            "current_a": None,
            "power_w": None,
            "remaining": 0.5,
        }
        for k, msg in enumerate(
            [good, {**good, "slot": None}, {**good, "slot": "0"}, {**good, "voltage_v": "16"}]
        ):
            w.add_message(cid, 10**9, json.dumps(msg).encode(), 10**9 + k)
        w.finish()
    check = check_log(path)
    assert check.total == 4 and check.invalid == 3
    assert check.invalid_fields == {
        ("/vehicle/0/battery", "slot"): 2,
        ("/vehicle/0/battery", "voltage_v"): 1,
    }
    assert "/vehicle/0/battery: slot: 2 of 4 messages" in check.summary()


def test_the_check_of_scene_messages_goes_as_far_as_protobuf_allows(tmp_path):
    """A scene message that does not decode, and one whose entity breaks each of the
    Foxglove checks (log time, unit quaternion, colour range, known frame, finite sizes)."""
    path = tmp_path / "bad_scene.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ids = {
            name: w.register_schema(name, "protobuf", sc.SCHEMAS[name].data)
            for name in (sc.FRAME_TRANSFORMS, sc.SCENE_UPDATE)
        }
        tf = w.register_channel(sc.TF_TOPIC, "protobuf", ids[sc.FRAME_TRANSFORMS])
        scene = w.register_channel(sc.SCENE_TOPIC, "protobuf", ids[sc.SCENE_UPDATE])
        stamp = fm.Timestamp(sec=1, nsec=0)
        transform = fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id="ned",
            child_frame_id="a",
            rotation=fm.Quaternion(w=1.0),
        )
        w.add_message(tf, 10**9, fm.FrameTransforms(transforms=[transform]).encode(), 10**9)
        cube = fm.CubePrimitive(
            pose=fm.Pose(orientation=fm.Quaternion(w=2.0)),
            size=fm.Vector3(x=math.nan),
            color=fm.Color(r=1.5, a=1.0),
        )
        entity = fm.SceneEntity(
            timestamp=fm.Timestamp(sec=1, nsec=5), frame_id="b", id="x", cubes=[cube]
        )
        w.add_message(scene, 10**9, fm.SceneUpdate(entities=[entity]).encode(), 10**9)
        w.add_message(scene, 10**9, b"\xff\xff", 10**9)
        w.finish()
    check = check_log(path)
    assert check.total == 3 and check.invalid == 2
    assert set(check.invalid_fields) == {
        (sc.SCENE_TOPIC, field)
        for field in (
            "(message)",
            "entities[].timestamp",
            "entities[].frame_id",
            "entities[].cubes[].pose.orientation",
            "entities[].cubes[].size.x",
            "entities[].cubes[].color",
        )
    }


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
vec12 = st.lists(finite_or_not, min_size=12, max_size=12)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    state=vec12,
    reference=st.one_of(st.none(), vec12),
    vehicle=st.lists(finite_or_not, min_size=6, max_size=6),
    battery=st.lists(finite_or_not, min_size=3, max_size=3),
    tensions=st.lists(finite_or_not, min_size=4, max_size=4),
)
def test_any_values_make_valid_messages_and_read_back(
    tmp_path, state, reference, vehicle, battery, tensions
):
    """Whatever floats the recorder is handed (NaN, ±inf included), every message it writes
    is valid, and the reader returns the finite values and NaN for the rest."""
    path = Path(tempfile.mkdtemp(dir=tmp_path)) / "gen.mcap"
    with FlightRecorder(path, META) as rec:
        rec.vehicle(1_000, 0, vehicle[:3], vehicle[3:], True, "OFFBOARD", True)
        rec.battery(1_000, 0, *battery)
        rec.payload(1_000, state, reference)
        rec.cable_command(1_000, tensions, tensions)
        rec.setpoints(1_000, [vehicle[:3]], [vehicle[3:]], [vehicle[:3]])
    check = check_log(path)
    assert check.invalid == 0, check.summary()
    log = read_flight(path)

    def same(got, sent) -> bool:
        return all(
            (math.isnan(g) and not math.isfinite(v)) or g == v
            for g, v in zip(got, sent, strict=True)
        )

    assert same(log.payload.state[0], state)
    if reference is None or not any(math.isfinite(v) for v in reference):
        assert np.isnan(log.payload.reference[0]).all()
    else:
        assert same(log.payload.reference[0], reference)
    assert same(log.vehicles[0].pos_ned_m[0], vehicle[:3])
    assert same(log.cable.tensions_n[0], tensions)
    assert same(
        [
            log.batteries[0].voltage_v[0],
            log.batteries[0].current_a[0],
            log.batteries[0].remaining[0],
        ],
        battery,
    )
