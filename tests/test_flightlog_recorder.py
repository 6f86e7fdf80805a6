"""The recorder writes a real MCAP (read back by the mcap package itself) and the reader
returns exactly what was written."""

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoder

from groundstation.flightlog import FlightMetadata, FlightRecorder, log_path, read_flight
from groundstation.flightlog import schemas as s
from groundstation.flightlog.reader import JsonDecoderFactory
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.model import STATE_NAMES

META = FlightMetadata(
    mission="paper-tf5",
    controller="proposed",
    plan_hash="abc123",
    vehicle_sysids=(11, 12, 13, 14),
    parameters={"gain": 1.5},
)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return write_synthetic_flight(tmp_path_factory.mktemp("rec") / "f.mcap", duration_s=6.0)


def test_reader_returns_what_was_written(flight):
    log = read_flight(flight.path)
    assert log.complete
    assert log.metadata is not None and log.metadata.vehicle_sysids == (1, 2, 3, 4)
    assert sorted(log.batteries) == [0, 1, 2, 3]
    for slot, b in log.batteries.items():
        np.testing.assert_array_equal(b.utc_ns, flight.battery_utc_ns[slot])
        np.testing.assert_array_equal(b.voltage_v, flight.voltage_v[slot])
        np.testing.assert_array_equal(b.current_a, flight.current_a[slot])
    np.testing.assert_array_equal(log.cable.utc_ns, flight.tension_utc_ns)
    np.testing.assert_array_equal(log.cable.tensions_n, flight.tensions_n)
    got = [(e.utc_ns, e.fields["from_state"], e.fields["to_state"]) for e in log.transitions]
    assert got == list(flight.transitions)
    n_ticks = len(flight.tension_utc_ns)
    assert log.payload.state.shape == (n_ticks, 12)
    assert log.setpoints.pos_ned_m.shape == (n_ticks, 4, 3)
    assert all(len(v.utc_ns) == n_ticks for v in log.vehicles.values())


def test_mcap_package_reads_the_file_with_json_and_protobuf_decoding(flight):
    """The mcap package's own reader decodes every channel: JSON ones with the JSON decoder,
    the 3D scene (the foxglove-sdk's protobuf schemas) with mcap-protobuf-support's."""
    with open(flight.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoderFactory(), ProtobufDecoder()])
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sc.id: sc for sc in summary.schemas.values()}
        scene_topics = {
            "/tf": "foxglove.FrameTransforms",
            "/scene": "foxglove.SceneUpdate",
            "/scene/static": "foxglove.SceneUpdate",
        }
        for ch in summary.channels.values():
            encodings = (ch.message_encoding, schemas[ch.schema_id].encoding)
            expected = (
                ("protobuf", "protobuf") if ch.topic in scene_topics else ("json", "jsonschema")
            )
            assert encodings == expected, ch.topic
        topics_schema = {ch.topic: schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert topics_schema["/vehicle/0/pose"] == "foxglove.PoseInFrame"
        assert topics_schema["/payload/pose"] == "foxglove.PoseInFrame"
        assert topics_schema["/control/setpoint_poses"] == "foxglove.PosesInFrame"
        assert topics_schema["/log"] == "foxglove.Log"
        assert scene_topics.items() <= topics_schema.items()
        count = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            count += 1
            if channel.topic in scene_topics:
                assert decoded.DESCRIPTOR.full_name == schema.name
                continue
            required = json.loads(schema.data)["required"]
            assert set(required) <= set(decoded), schema.name
            ts = decoded["timestamp"]
            assert ts["sec"] * 10**9 + ts["nsec"] == message.log_time
        assert count == summary.statistics.message_count
        (meta,) = list(reader.iter_metadata())
        assert meta.name == "flight" and meta.metadata["vehicle_sysids"] == "1,2,3,4"


def test_non_finite_values_are_null_and_read_back_as_nan(tmp_path):
    path = tmp_path / "nan.mcap"
    with FlightRecorder(path, META) as rec:
        rec.battery(1_000, 0, 16.0, 10.0, float("nan"))
        rec.battery(2_000, 1, 16.0, float("nan"), 0.5)
    raw = path.read_bytes()
    assert b"NaN" not in raw
    log = read_flight(path)
    assert math.isnan(log.batteries[0].remaining[0])
    assert math.isnan(log.batteries[1].current_a[0])
    assert log.metadata == META


def test_events_at_one_time_read_back_in_the_order_written(tmp_path):
    """A simulator's clock stamps a tick's events alike (the preflight's checks, one tick)."""
    path = tmp_path / "ties.mcap"
    with FlightRecorder(path, META) as rec:
        for check in ("plan model", "parameters", "links", "disarmed"):
            rec.preflight(5_000, check, True, f"{check} ok")
    log = read_flight(path)
    assert [e.fields["check"] for e in log.preflight] == [
        "plan model",
        "parameters",
        "links",
        "disarmed",
    ]
    assert {e.utc_ns for e in log.preflight} == {5_000}


def test_payload_pose_quaternion_and_state_layout(tmp_path):
    assert [f"{n}" for n in s.PAYLOAD_STATE_FIELDS] == [
        "pos_ned_m",
        "euler_rad",
        "vel_ned_mps",
        "rates_body_radps",
    ]
    assert STATE_NAMES[3:6] == ("roll_rad", "pitch_rad", "yaw_rad")  # Ω follows p, as here
    path = tmp_path / "q.mcap"
    x = np.arange(12, dtype=float) * 0.0
    x[5] = 0.8  # yaw
    with FlightRecorder(path, META) as rec:
        rec.payload(5, x, x)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoderFactory()])
        (msg,) = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/payload/pose"])]
    q = msg["pose"]["orientation"]
    assert q["z"] == pytest.approx(math.sin(0.4)) and q["w"] == pytest.approx(math.cos(0.4))
    np.testing.assert_allclose(read_flight(path).payload.state[0], x)


def test_existing_log_is_never_overwritten(tmp_path):
    path = tmp_path / "x.mcap"
    FlightRecorder(path, META).close()
    with pytest.raises(FileExistsError):
        FlightRecorder(path, META)


def test_log_path_names_time_mission_controller(tmp_path):
    p = log_path(tmp_path, "paper tf5", "proposed/lqr", 1_750_000_000 * 10**9)
    assert p == tmp_path / "20250615T150640Z_paper-tf5_proposed-lqr.mcap"
