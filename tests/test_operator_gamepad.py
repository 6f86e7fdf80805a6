"""Gamepad input through pygame's real joystick path, with SDL virtual joysticks."""

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

from groundstation.mission.machine import Event, State
from groundstation.operator.commands import Command, mission_event
from groundstation.operator.gamepad import GamepadReader, pygame
from groundstation.operator.mapping import load_mapping

from .virtual_gamepad import VirtualGamepad


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _run_for(r: GamepadReader, clock: FakeClock, seconds: float, step_s: float = 0.01) -> None:
    """Poll as the gamepad thread does (100 Hz) while `seconds` pass."""
    end = clock.now + seconds
    while clock.now < end - 1e-9:
        clock.now = min(end, clock.now + step_s)
        r.poll()


@pytest.fixture
def reader():
    pygame.init()
    pygame.joystick.init()
    clock = FakeClock()
    commands, connections = [], []
    r = GamepadReader(
        load_mapping(),
        lambda c, t: commands.append(c),
        lambda ok, name: connections.append(ok),
        clock,
    )
    yield r, commands, connections, clock
    pygame.quit()


def test_buttons_combos_hold_hat_and_dead_zone(reader):
    r, commands, connections, clock = reader
    pad = VirtualGamepad()
    r.poll()
    assert connections == [True] and r.status.connected
    pad.button(0, True)  # A
    pad.button(0, False)
    pad.button(1, True)  # B
    pad.button(1, False)
    r.poll()
    assert commands == [Command.NEXT, Command.LAND]
    pad.button(4, True)  # LB
    r.poll()
    assert commands[-1] == Command.LAND  # LB alone does nothing
    pad.button(5, True)  # + RB
    r.poll()
    assert commands[-1] == Command.SAFETY
    pad.button(4, False)
    pad.button(5, False)
    pad.button(6, True)  # Back + Start must be held 1 s
    pad.button(7, True)
    r.poll()
    _run_for(r, clock, 0.5)
    assert Command.KILL not in commands
    _run_for(r, clock, 0.6)
    assert commands.count(Command.KILL) == 1  # once per hold
    pad.button(6, False)
    pad.button(7, False)
    pad.hat((0, -1))  # D-pad down
    pad.hat((0, 0))
    r.poll()
    assert commands[-1] == Command.PLAN_NEXT
    n = len(commands)
    pad.axis(1, 0.2)  # inside the dead zone: nothing
    pad.axis(1, 0.6)  # between dead zone and threshold: nothing
    r.poll()
    assert len(commands) == n
    pad.axis(1, -0.9)  # stick up past the threshold: once
    pad.axis(1, -1.0)
    r.poll()
    assert commands[n:] == [Command.PLAN_PREV]
    pad.axis(1, 0.0)  # re-arms
    pad.axis(1, -0.95)
    r.poll()
    assert commands[n:] == [Command.PLAN_PREV, Command.PLAN_PREV]
    assert r.status.last_command == Command.PLAN_PREV
    pad.detach()
    r.poll()
    assert connections == [True, False]


def test_disconnect_drops_held_input_and_reconnect_sends_nothing(reader):
    r, commands, connections, clock = reader
    pad = VirtualGamepad()
    r.poll()
    pad.button(6, True)
    pad.button(7, True)  # a kill hold in progress
    r.poll()
    pad.detach()
    r.poll()
    assert connections == [True, False] and not r.status.connected
    _run_for(r, clock, 5.0)
    assert Command.KILL not in commands  # the held combo died with the pad
    again = VirtualGamepad()
    r.poll()
    assert connections == [True, False, True] and r.status.connected
    _run_for(r, clock, 5.0)
    assert commands == []  # reconnecting resumes nothing by itself
    again.button(0, True)
    r.poll()
    assert commands == [Command.NEXT]  # the new instance id is followed
    again.detach()
    r.poll()


def test_next_means_the_natural_next_state():
    assert mission_event(Command.NEXT, State.GROUND) is Event.TAKE_OFF
    assert mission_event(Command.NEXT, State.HOVER) is Event.FOLLOW
    assert mission_event(Command.NEXT, State.FOLLOW_TRAJ) is None
    assert mission_event(Command.PLAN_NEXT, State.GROUND) is None
    assert mission_event(Command.SAFETY, State.HOVER) is Event.SAFETY


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[buttons]\n0 = "JUMP"\n', "field buttons.0: unknown command 'JUMP'"),
        ('[buttons]\n99 = "LAND"\n', "field buttons.99: '99': allowed a button index 0..63"),
        ('[[combos]]\nbuttons = [4]\ncommand = "SAFETY"\n', "combos[0].buttons: allowed a list"),
        ("[sticks]\ndead_zone = 0.9\nthreshold = 0.5\n", "sticks.threshold: 0.5: allowed"),
    ],
)
def test_bad_mapping_names_file_and_field(tmp_path, text, message):
    path = tmp_path / "pad.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_mapping(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_thread_delivers_commands_and_loss():
    import threading
    import time

    from groundstation.operator.gamepad import GamepadThread

    got, links = [], []
    seen = threading.Event()

    def on_command(command, t):
        got.append(command)
        seen.set()

    thread = GamepadThread(load_mapping(), on_command, lambda ok, name: links.append(ok))
    thread.start()
    try:
        pad = VirtualGamepad()
        deadline = time.monotonic() + 3.0
        while not thread.status.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert thread.status.connected
        pad.button(2, True)  # X = HOLD
        assert seen.wait(3.0)
        assert got == [Command.HOLD]
        pad.detach()
        deadline = time.monotonic() + 3.0
        while thread.status.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert links == [True, False]
    finally:
        thread.stop()


def test_a_stale_reader_drops_the_input_queued_meanwhile_and_says_so():
    pygame.init()
    pygame.joystick.init()
    clock, commands, connections, gaps = FakeClock(), [], [], []
    r = GamepadReader(
        load_mapping(),
        lambda c, t: commands.append(c),
        lambda ok, name: connections.append(ok),
        clock,
        on_stale=gaps.append,
    )
    pad = VirtualGamepad()
    try:
        r.poll()
        pad.axis(1, -0.9)  # stick up: PLAN_PREV, once
        pad.button(6, True)
        pad.button(7, True)  # a kill hold begins
        r.poll()
        assert commands == [Command.PLAN_PREV]
        clock.now += 0.7  # the reader was not polled for longer than stale_after_s
        pad.button(0, True)  # A, pressed during the gap
        pad.button(0, False)
        pad.axis(1, -1.0)  # the stick, still up
        r.poll()
        assert gaps == [pytest.approx(0.7)]
        _run_for(r, clock, 1.5)  # the kill hold would be complete, had it survived the gap
        pad.axis(1, -0.95)  # still held up after the gap: not a new deflection
        _run_for(r, clock, 0.1)
        assert commands == [Command.PLAN_PREV]  # neither the late A, the kill, nor the stick
        assert r.status.connected  # plug events still count
        pad.button(1, True)  # B, pressed after the gap
        pad.axis(1, 0.0)  # the stick centred ...
        pad.axis(1, -0.95)  # ... and pushed again
        _run_for(r, clock, 0.1)
        assert commands == [Command.PLAN_PREV, Command.LAND, Command.PLAN_PREV]
        assert len(gaps) == 1
        pad.detach()
        r.poll()
        assert connections == [True, False]
    finally:
        pygame.quit()


def _wait_for(predicate, timeout_s=3.0) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_the_watchdog_reports_a_stalled_reader_lost_and_a_dead_one_for_good(monkeypatch):
    import threading
    import time

    from groundstation.operator.gamepad import GamepadThread

    got, links = [], []
    release = threading.Event()
    thread = GamepadThread(
        load_mapping(),
        lambda c, t: got.append(c),
        lambda ok, name: links.append((ok, name)),
        timeout_s=0.3,
    )
    thread.start()
    pad = VirtualGamepad()
    try:
        assert _wait_for(lambda: thread.status.connected)
        poll = GamepadReader.poll

        def stalled_poll(self):  # the reader thread blocked, e.g. in a driver call
            release.wait(5.0)
            poll(self)

        monkeypatch.setattr(GamepadReader, "poll", stalled_poll)
        assert _wait_for(lambda: len(links) == 2)
        ok, why = links[1]
        assert not ok and "reader silent since" in why
        assert "reader silent since" in thread.status.fault
        pad.button(2, True)  # X = HOLD, pressed while nobody reads the pad
        pad.button(2, False)
        monkeypatch.setattr(GamepadReader, "poll", poll)
        time.sleep(0.1)
        release.set()
        assert _wait_for(lambda: len(links) == 3)
        assert links[2][0] and thread.status.fault == ""
        time.sleep(0.2)
        assert got == []  # the press made during the stall is never sent

        def failing_poll(self):
            raise OSError("joystick driver gone")

        monkeypatch.setattr(GamepadReader, "poll", failing_poll)
        assert _wait_for(lambda: len(links) == 4)
        assert not links[3][0] and "reader failed" in links[3][1]
        assert "joystick driver gone" in thread.status.fault
        time.sleep(0.5)
        assert len(links) == 4 and "reader failed" in thread.status.fault  # for good
    finally:
        release.set()
        thread.stop()
        pad.detach()


def test_the_thread_reports_a_gap_the_reader_dropped_input_over(monkeypatch):
    """Without the watchdog: input dropped after a stall inside pygame's event fetch is
    reported by the reader."""
    import threading
    import time

    from groundstation.operator.gamepad import GamepadThread

    links = []
    stall = threading.Event()
    monkeypatch.setattr(GamepadThread, "_watch", lambda self: None)  # the reader alone
    thread = GamepadThread(
        load_mapping(), lambda c, t: None, lambda ok, name: links.append((ok, name)), timeout_s=0.2
    )
    thread.start()
    pad = VirtualGamepad()
    try:
        assert _wait_for(lambda: thread.status.connected)
        fetch = pygame.event.get

        def stalled_fetch(*args, **kwargs):
            if stall.is_set():
                stall.clear()
                time.sleep(0.4)  # e.g. a driver call that blocks
            return fetch(*args, **kwargs)

        monkeypatch.setattr(pygame.event, "get", stalled_fetch)
        stall.set()
        time.sleep(0.15)
        pad.button(0, True)  # A, pressed while the reader is stuck: dropped, and said so
        assert _wait_for(lambda: len(links) == 3)
        assert links[1][0] is False and "input dropped" in links[1][1]
        assert links[2][0] is True  # polling again: reported, nothing resumed
    finally:
        thread.stop()
        pad.detach()
