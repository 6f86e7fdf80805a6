"""One mission's log: valid against its schemas, its 3D scene right, its layout's fields.

The flight goes through every state (GROUND, TAKE_OFF, HOVER, FOLLOW_TRAJ, HOVER by HOLD,
LANDING, then SAFETY when the payload's link is cut while landing, and GROUND), flown once
in simulated time (the runner, mock world and recorder `groundstation fly --mock` uses;
marker `alone`: CPU-bound). Every message of every channel of its log is checked
(tests/log_validation.py), and what the command line's printer and summary say of the
payload's SAFETY; the recorder's own conversions are checked on generated input. What only
the real path shows (the live view over WebSocket, the battery rate the fleet asks PX4 for)
is a real-time flight's (`tests/test_fly_mock.py`, the double Ctrl-C).
"""

from __future__ import annotations

import importlib.util
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import foxglove.messages as fm
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoder

from groundstation.flightlog import FlightMetadata, FlightRecorder, read_flight
from groundstation.flightlog import scene as sc
from groundstation.flightlog import schemas as s
from groundstation.fly.headless import event_printer, flight_summary
from groundstation.model import PayloadParams, rotation_body_to_ned
from groundstation.simtime.flight import SimFlight
from tests.log_validation import check_log, log_channels
from tests.simtime_support import assert_all_down_and_disarmed, fly_recorded

ROOT = Path(__file__).resolve().parents[1]
# FOLLOW_TRAJ for 1 s only, then HOLD: the plan starts at rest, and its fast middle part is
# where a heavily loaded machine pushed the tracking error over its bound (TRACKING_ERROR:
# SAFETY before LANDING, twice in runs at load average 10-22 on the 2 cores).
FOLLOW_S = 1.0
EVERY_STATE_SCRIPT = f"""\
TAKE_OFF
wait HOVER
sleep 1
FOLLOW
wait FOLLOW_TRAJ
sleep {FOLLOW_S}
HOLD
wait HOVER
sleep 0.5
LAND
wait LANDING
wait GROUND
"""
LAYOUT = ROOT / "foxglove" / "multilift.json"
LAYOUT_SCRIPT = ROOT / "scripts" / "foxglove_layout.py"
PAYLOAD_CUT_WHILE_LANDING = "link-loss:vehicle=100,at=LANDING+1"
META = FlightMetadata("m", "c", "0" * 16, (1, 2, 3, 4))


@dataclass(frozen=True)
class Flight:
    sim: SimFlight
    log: Path


@pytest.fixture(scope="module")
def every_state_flight(tmp_path_factory) -> Flight:
    """The one flight, in simulated time, recorded as `groundstation fly` records it."""
    tmp = tmp_path_factory.mktemp("every_state")
    flight, log = fly_recorded(tmp / "logs", EVERY_STATE_SCRIPT, faults=[PAYLOAD_CUT_WHILE_LANDING])
    return Flight(flight, log)


@pytest.mark.alone
def test_the_flight_visits_every_state(every_state_flight):
    log = read_flight(every_state_flight.log)
    assert not every_state_flight.sim.result.ok, every_state_flight.sim.result  # SAFETY: exit 1
    assert log.complete
    alarms = [a.fields["message"] for a in log.alarms]
    assert [e.fields["to_state"] for e in log.transitions] == [
        "TAKE_OFF",
        "HOVER",
        "FOLLOW_TRAJ",
        "HOVER",
        "LANDING",
        "SAFETY",
        "GROUND",
    ], alarms
    assert any(a.fields["monitor"] == "PAYLOAD_STALE" for a in log.alarms)


@pytest.mark.alone
def test_the_stale_payloads_safety_is_said_and_every_vehicle_ends_down(every_state_flight, capsys):
    """The command line's printer and summary on the flight's records and result: the
    transition to SAFETY in LANDING, the PAYLOAD_STALE alarm, the summary's SAFETY reason;
    every vehicle disarmed on the ground, in the log and in the world's truth."""
    sim = every_state_flight.sim
    show = event_printer()
    for record in sim.records:
        show(record)
    out = capsys.readouterr().out + flight_summary(sim.result)
    assert "LANDING → SAFETY" in out and "PAYLOAD_STALE" in out, out
    assert "SAFETY: payload estimate" in out, out
    log = read_flight(every_state_flight.log)
    assert all(not series.armed[-1] for series in log.vehicles.values())  # all disarmed
    assert all(series.pos_ned_m[-1, 2] > -0.05 for series in log.vehicles.values())  # down
    assert_all_down_and_disarmed(sim.truth)


@pytest.mark.alone
def test_every_message_of_every_channel_is_valid(every_state_flight):
    path = every_state_flight.log
    check = check_log(path)
    print(check.summary())
    assert check.invalid == 0, check.summary()
    declared = _declared_topics(path)
    assert set(check.messages) == declared, (
        f"channels without messages: {declared - set(check.messages)}"
    )


@pytest.mark.alone
def test_scene_draws_what_the_telemetry_says(every_state_flight):
    """At every FOLLOW_TRAJ tick: each cable runs from its vehicle's logged position to its
    attachment point on the logged payload pose, coloured by the tick's commanded tension;
    the plan's path starts at the first FOLLOW_TRAJ tick's reference."""
    path = every_state_flight.log
    log = read_flight(path)
    params = PayloadParams()  # the hardware plan's payload is the paper's
    follow = [e.utc_ns for e in log.transitions if e.fields["to_state"] in ("FOLLOW_TRAJ", "HOVER")]
    t0, t1 = follow[1], follow[2]  # FOLLOW_TRAJ → HOVER
    scenes = {t: m for t, m in _decoded(path, sc.SCENE_TOPIC) if t0 < t < t1}
    assert len(scenes) > 0.85 * FOLLOW_S * log.metadata.control_rate_hz
    payload = dict(zip(log.payload.utc_ns.tolist(), log.payload.state, strict=True))
    cable = dict(zip(log.cable.utc_ns.tolist(), log.cable.tensions_n, strict=True))
    vehicles = {
        slot: dict(zip(v.utc_ns.tolist(), v.pos_ned_m, strict=True))
        for slot, v in log.vehicles.items()
    }
    for t, update in scenes.items():
        lines = {e.id: e.lines[0] for e in update.entities if e.id.startswith("cable")}
        assert sorted(lines) == ["cable0", "cable1", "cable2", "cable3"]
        x = payload[t]
        rot = rotation_body_to_ned(x[3:6])
        for slot in range(4):
            line = lines[f"cable{slot}"]
            top, bottom = ([p.x, p.y, p.z] for p in line.points)
            np.testing.assert_allclose(top, vehicles[slot][t], atol=1e-9)
            attach = x[0:3] + rot @ np.array(params.attachments_body_m[slot])
            np.testing.assert_allclose(bottom, attach, atol=1e-9)
            rgba = sc.tension_rgba(cable[t][slot], params.hover_tension_n(), params.tension_max_n)
            c = line.color
            np.testing.assert_allclose([c.r, c.g, c.b, c.a], rgba, atol=1e-12)
    plans = [
        e for _, m in _decoded(path, sc.STATIC_TOPIC) for e in m.entities if e.id == sc.PLAN_ID
    ]
    assert plans, "no plan path"
    start = plans[0].lines[0].points[0]
    # the first FOLLOW_TRAJ tick stamps its snapshot before the transition: within a period
    near = np.abs(log.payload.utc_ns - t0) < 1e9 / log.metadata.control_rate_hz
    miss = np.linalg.norm(log.payload.reference[near, 0:3] - [start.x, start.y, start.z], axis=1)
    assert miss.min() < 1e-9, miss


@pytest.mark.alone
def test_the_layout_is_the_scripts_and_names_only_what_the_log_has(every_state_flight):
    """foxglove/multilift.json is what scripts/foxglove_layout.py writes, and every topic and
    message field its panels name is in the flight's log: scene topics with the SDK's
    SceneUpdate schema, each plotted field a number in every message of its topic."""
    spec = importlib.util.spec_from_file_location("foxglove_layout", LAYOUT_SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    text = LAYOUT.read_text()
    assert text == script.layout_json(), "run scripts/foxglove_layout.py"
    panels = list(_panels(json.loads(text)))
    kinds = sorted(p["panelType"] for p in panels)
    assert kinds == ["Log", "Plot", "Plot", "StateTransitions", "ThreeDee"]
    channels = log_channels(every_state_flight.log)
    decoded = _json_messages(every_state_flight.log)
    for panel in panels:
        config = panel["config"]
        for topic in config.get("topics", {}):
            assert channels[topic] == (sc.SCENE_UPDATE, "protobuf"), topic
        if "topicToRender" in config:
            assert channels[config["topicToRender"]] == (s.LOG, "json")
        for series in config.get("paths", []):
            topic, _, field = series["value"].partition(".")
            values = [_field_value(m, field) for m in decoded[topic]]
            assert values, series["value"]
            wanted = str if panel["panelType"] == "StateTransitions" else float
            assert all(isinstance(v, wanted | int) for v in values), series["value"]


def _panels(node):
    if isinstance(node, dict):
        if node.get("type") == "panel":
            yield node
        for value in node.values():
            yield from _panels(value)
    elif isinstance(node, list):
        for value in node:
            yield from _panels(value)


def _field_value(msg: dict, field: str):
    """`tensions_n[2]` or `power_w` of a decoded JSON message."""
    name, _, index = field.partition("[")
    value = msg[name]
    return value[int(index.rstrip("]"))] if index else value


def _json_messages(path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def _decoded(path, topic):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoder()])
        for _, _, message, msg in reader.iter_decoded_messages(topics=[topic]):
            yield message.log_time, msg


@pytest.mark.alone
def test_reference_is_null_exactly_while_no_controller_runs(every_state_flight):
    """The README's table: `reference` null in GROUND, TAKE_OFF, LANDING and SAFETY, an
    object in HOVER and FOLLOW_TRAJ. A tick stamps its snapshot before it handles the
    commands that change the state, so the ticks within one period of a transition are
    left out."""
    log = read_flight(every_state_flight.log)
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
    return set(log_channels(path))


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
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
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
