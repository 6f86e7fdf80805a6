"""A script's `wait replan`, `wait replanner` and `wait file` count in the flight's clock: on
a virtual clock they time out, or return, at the simulated time the script asked for, whatever
the wall time."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from groundstation.mission.script import ScriptTimeout, parse_script, play
from groundstation.simtime.loop import VirtualClock, VirtualTimeLoop

POLL_S = 0.02  # the waits' poll period


class _Runner:
    """What `play` reads of a runner: its clock, the flight's end, the re-planning's status
    (`status` until `ready_at_s` on the clock, then "ready")."""

    def __init__(self, clock: VirtualClock, status: str, ready_at_s: float) -> None:
        self.clock = clock
        self.flight_over = asyncio.Event()
        self._status, self._ready_at_s = status, ready_at_s

    def _now_status(self) -> str:
        return "ready" if self.clock.now_s() >= self._ready_at_s else self._status

    @property
    def replan_status(self) -> str:
        return self._now_status()

    @property
    def replanner_status(self) -> str:
        return self._now_status()

    async def next_tick(self) -> None:
        await self.clock.sleep(POLL_S)


def _play(
    line: str, status: str, ready_at_s: float, release: Path | None = None
) -> tuple[float, Exception | None]:
    """Play the one-line script; the virtual time it ended at, and what it raised. `release`,
    if given, is created at `ready_at_s` on the clock."""

    async def main():
        clock = VirtualClock(asyncio.get_running_loop())
        if release is not None:
            asyncio.get_running_loop().call_at(ready_at_s, release.touch)
        try:
            await play(_Runner(clock, status, ready_at_s), parse_script(line))
        except ScriptTimeout as exc:
            return clock.now_s(), exc
        return clock.now_s(), None

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(main())


@settings(max_examples=30, deadline=None)
@given(
    which=st.sampled_from([("replan", "pending"), ("replanner", "starting")]),
    timeout_s=st.floats(0.0, 120.0),
)
def test_a_wait_that_never_ends_times_out_in_the_flights_time(which, timeout_s):
    what, status = which
    ended_s, raised = _play(f"wait {what} {timeout_s!r}", status, float("inf"))
    assert isinstance(raised, ScriptTimeout)
    assert f"after {timeout_s:g} s" in str(raised)
    start_s = POLL_S if what == "replan" else 0.0  # `wait replan` waits for a tick first
    assert start_s + timeout_s < ended_s <= start_s + timeout_s + POLL_S + 1e-6


@settings(max_examples=30, deadline=None)
@given(
    what=st.sampled_from(["replan", "replanner"]),
    ready_at_s=st.floats(0.0, 100.0),
)
def test_a_wait_returns_at_the_first_poll_once_ready(what, ready_at_s):
    status = "pending" if what == "replan" else "starting"
    ended_s, raised = _play(f"wait {what} 120", status, ready_at_s)
    assert raised is None
    assert ready_at_s <= ended_s <= max(ready_at_s, POLL_S) + POLL_S + 1e-6


@pytest.mark.parametrize(("what", "status"), [("replan", "dropped"), ("replanner", "no NLP")])
def test_a_wait_for_what_will_not_come_stops_the_script(what, status):
    _, raised = _play(f"wait {what} 10", status, float("inf"))
    assert isinstance(raised, ScriptTimeout) and f"({status})" in str(raised)


@settings(max_examples=20, deadline=None)
@given(ready_at_s=st.floats(0.0, 100.0), timeout_s=st.floats(0.0, 100.0))
@example(ready_at_s=5.0, timeout_s=6.0)  # made at the poll at 4.999999999999981
def test_a_wait_for_a_file_holds_the_script_until_it_appears_or_times_out(
    tmp_path_factory, ready_at_s, timeout_s
):
    assume(abs(ready_at_s - timeout_s) > 2 * POLL_S)  # which comes first is clear
    release = tmp_path_factory.mktemp("release") / "go"
    ended_s, raised = _play(f"wait file {release} {timeout_s!r}", "", ready_at_s, release)
    assert (raised is None) == (ready_at_s < timeout_s), (raised, ended_s)
    if raised is None:
        # asyncio runs a timer due within its clock's resolution of now: the file can be
        # made at a poll 2e-14 s before `ready_at_s` (the polls' sum of 0.02 s steps)
        early_s = time.get_clock_info("monotonic").resolution  # asyncio's resolution
        assert release.exists() and ready_at_s - early_s <= ended_s <= ready_at_s + POLL_S + 1e-6
    else:
        assert isinstance(raised, ScriptTimeout)
        assert f"{release} was not there after {timeout_s:g} s" in str(raised)
        assert timeout_s < ended_s <= timeout_s + POLL_S + 1e-6
