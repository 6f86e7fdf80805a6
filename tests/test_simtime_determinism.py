"""The same scenario and seed give the same flight: every TickRecord and MissionEvent the
runner publishes, and every message of the flight's MCAP log.

The scenario draws random numbers (30 % packet loss on every link for 2 s of HOVER, from the
links' seeded streams), and it is recorded as `fly` records. What differs between two runs
is only what does not come from the simulation: the log-space preflight check states the
log directory and its free bytes (a property of the disk, in its event and in the log's
/preflight and /log messages). The recorder stamps no message with wall time; the file's
name carries the wall-clock UTC it was opened at, and its chunks close at the writer's
wall-clock flushes (every 0.5 s), so the files' bytes differ while their messages do not.
A second seed draws other losses: other records, the same outcome.
"""

from __future__ import annotations

import pickle
import re

import pytest
from mcap.reader import make_reader

from groundstation.mission.machine import State
from tests.simtime_support import fly_recorded, ticks

# CPU-bound for tens of seconds: beside a real-time flight it starves it
pytestmark = pytest.mark.alone

SCRIPT = "TAKE_OFF\nwait HOVER\nsleep 2\nLAND\nwait GROUND\n"
FAULTS = ["packet-loss:value=30,at=HOVER,duration=2"]
LOG_SPACE = re.compile(r"(log space: ok |log space: |\"reason\":\")\S+: \d+ bytes free")


def _fly_recorded(log_dir, seed: int):
    return fly_recorded(log_dir, SCRIPT, faults=FAULTS, seed=seed)


def _messages(path) -> list[tuple]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [
            (channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, channel, m in reader.iter_messages(log_time_order=False)
        ]


def _metadata(path) -> list[tuple]:
    with open(path, "rb") as f:
        return [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]


def _without_log_space(text: str) -> str:
    return LOG_SPACE.sub(r"\1<dir>: <n> bytes free", text)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    return [
        _fly_recorded(tmp_path_factory.mktemp(f"run{k}"), seed) for k, seed in enumerate((7, 7, 8))
    ]


def test_the_scenario_flies_and_loses_packets(flights):
    for flight, _ in flights:
        assert flight.result.ok and flight.result.reason == "landed"
        hover = ticks(flight.records, State.HOVER)
        gaps_s = [v.heard_age_s for t in hover for v in t.snapshot.vehicles]
        assert 0.025 < max(gaps_s) < 0.5  # messages lost, links alive


def test_the_same_seed_publishes_the_same_records(flights):
    (a, _), (b, _), _ = flights
    assert len(a.records) == len(b.records) > 1000
    differing = [
        k
        for k, (x, y) in enumerate(zip(a.records, b.records, strict=True))
        if pickle.dumps(x) != pickle.dumps(y)
    ]
    assert len(differing) == 1  # the log-space check, and nothing else
    x, y = a.records[differing[0]], b.records[differing[0]]
    assert x.text.startswith("log space:") and x.text != y.text
    assert _without_log_space(x.text) == _without_log_space(y.text)
    assert a.truth == b.truth and a.sim_s == b.sim_s


def test_the_same_seed_writes_the_same_log_messages(flights):
    (_, path_a), (_, path_b), _ = flights
    ma, mb = _messages(path_a), _messages(path_b)
    assert len(ma) == len(mb) > 10_000
    differing = [(x, y) for x, y in zip(ma, mb, strict=True) if x != y]
    assert sorted(x[0] for x, _ in differing) == ["/log", "/preflight"]
    for x, y in differing:
        assert x[:4] == y[:4]  # same topic, times and sequence
        assert _without_log_space(x[4].decode()) == _without_log_space(y[4].decode())
    assert _metadata(path_a) == _metadata(path_b)
    assert path_a.name != path_b.name or path_a.read_bytes() != path_b.read_bytes()


def test_another_seed_draws_other_losses(flights):
    (a, _), _, (c, _) = flights
    hover_a = ticks(a.records, State.HOVER)
    hover_c = ticks(c.records, State.HOVER)
    ages_a = [tuple(v.heard_age_s for v in t.snapshot.vehicles) for t in hover_a]
    ages_c = [tuple(v.heard_age_s for v in t.snapshot.vehicles) for t in hover_c]
    assert ages_a != ages_c  # other messages lost

    def until_hover(records):
        all_ticks = ticks(records)
        return all_ticks[: next(k for k, t in enumerate(all_ticks) if t.state is State.HOVER)]

    before_a, before_c = until_hover(a.records), until_hover(c.records)
    assert len(before_a) == len(before_c) > 500
    assert all(
        pickle.dumps(x.snapshot.vehicles) == pickle.dumps(y.snapshot.vehicles)
        for x, y in zip(before_a, before_c, strict=True)
    )  # no loss before HOVER: the same flight up to there
