"""Gamepad input through pygame's joystick API, with no window (SDL_VIDEODRIVER=dummy).

`GamepadReader` turns pygame joystick events into operator commands by a mapping. It follows
one pad at a time by its SDL instance id: the first pad plugged in becomes the active pad;
when the active pad is removed the reader reports the loss (the runner turns that into a
SAFETY event while airborne) and forgets every held button, so no input is ever held over a
disconnect. A pad plugged in again is reported as connected and sends nothing by itself.

A reader that was not polled for longer than `stale_after_s` (a stalled or starved thread)
drops the input queued meanwhile, forgets every held button and ignores a stick until it
has been back in its dead zone: a press the operator made half a second ago is not sent
late, and a hold does not complete across the gap. If that dropped any input, it says so
through `on_stale(gap_s)`.

`GamepadThread` runs a reader in its own thread (pygame's event queue must be pumped by the
thread that initialised it) and hands commands and connection changes to callbacks. A
watchdog beside it reports the pad lost when the reader stops polling (stalled, or dead of
an exception) while a pad is connected: the operator's presses would no longer get through.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from groundstation.fleet.config import Limits
from groundstation.operator.commands import Command
from groundstation.operator.mapping import AxisBinding, Combo, GamepadMapping

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame

LOG = logging.getLogger("groundstation.gamepad")
DEVICE_EVENTS = (pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED)
DEFAULT_STALE_AFTER_S = Limits.gamepad_timeout_s  # the fleet file's default
MIN_TIMEOUT_POLLS = 10  # a timeout shorter than this many poll periods would drop all input


@dataclass(frozen=True)
class GamepadStatus:
    """What the UI shows: whether a pad is connected, which, and the last command it sent."""

    connected: bool
    name: str = ""
    instance_id: int | None = None
    last_command: Command | None = None
    last_command_s: float | None = None  # monotonic time
    fault: str = ""  # the reader stalled or failed: the pad's input is not reaching anyone


CommandSink = Callable[[Command, float], None]
ConnectionSink = Callable[[bool, str], None]
StaleSink = Callable[[float], None]


class GamepadReader:
    """Translates pygame joystick events into commands; call `poll()` regularly."""

    def __init__(
        self,
        mapping: GamepadMapping,
        on_command: CommandSink,
        on_connection: ConnectionSink,
        clock: Callable[[], float] = time.monotonic,
        stale_after_s: float = DEFAULT_STALE_AFTER_S,
        on_stale: StaleSink | None = None,
    ):
        self._mapping = mapping
        self._on_command = on_command
        self._on_connection = on_connection
        self._clock = clock
        self._stale_after_s = stale_after_s
        self._on_stale = on_stale
        self._polled_s: float | None = None
        self._joystick: pygame.joystick.JoystickType | None = None
        self._pressed: set[int] = set()
        self._combo_since: dict[Combo, float] = {}
        self._combo_fired: set[Combo] = set()
        self._axis_armed: dict[AxisBinding, bool] = {a: True for a in mapping.axes}
        self._status = GamepadStatus(connected=False)

    @property
    def status(self) -> GamepadStatus:
        return self._status

    def poll(self) -> None:
        """Handle every queued pygame event, then fire held combos that are due. After a gap
        longer than `stale_after_s` only plug and unplug events count (see the module)."""
        events = pygame.event.get()  # timed after: a stall inside the fetch counts too
        now = self._clock()
        gap_s = now - self._polled_s if self._polled_s is not None else 0.0
        self._polled_s = now
        stale = gap_s > self._stale_after_s
        if stale:
            self._release_all()
            self._axis_armed = {a: False for a in self._mapping.axes}  # until centred again
            dropped = [e for e in events if e.type not in DEVICE_EVENTS]
            if dropped and self._on_stale is not None:  # an input the operator made is lost
                self._on_stale(gap_s)
        for event in events:
            if not stale or event.type in DEVICE_EVENTS:
                self.handle(event)
        for combo, since in list(self._combo_since.items()):
            if combo not in self._combo_fired and now - since >= combo.hold_s:
                self._combo_fired.add(combo)
                self._emit(combo.command, now)

    def handle(self, event: pygame.event.Event) -> None:
        if event.type == pygame.JOYDEVICEADDED:
            if self._joystick is None:
                self._attach(event.device_index)
            return
        if event.type == pygame.JOYDEVICEREMOVED:
            if self._joystick is not None and event.instance_id == self._status.instance_id:
                self._detach()
            return
        if (
            self._joystick is None
            or getattr(event, "instance_id", None) != self._status.instance_id
        ):
            return
        if event.type == pygame.JOYBUTTONDOWN:
            self._button_down(event.button)
        elif event.type == pygame.JOYBUTTONUP:
            self._button_up(event.button)
        elif event.type == pygame.JOYHATMOTION:
            command = self._mapping.hat.get(tuple(event.value))
            if command is not None:
                self._emit(command, self._clock())
        elif event.type == pygame.JOYAXISMOTION:
            self._axis(event.axis, event.value)

    def _attach(self, device_index: int) -> None:
        joystick = pygame.joystick.Joystick(device_index)
        joystick.init()
        self._joystick = joystick
        self._status = GamepadStatus(
            True,
            joystick.get_name(),
            joystick.get_instance_id(),
            self._status.last_command,
            self._status.last_command_s,
        )
        self._on_connection(True, joystick.get_name())

    def _release_all(self) -> None:
        """Forget every held button, combo and deflected stick."""
        self._pressed.clear()
        self._combo_since.clear()
        self._combo_fired.clear()
        self._axis_armed = {a: True for a in self._mapping.axes}

    def _detach(self) -> None:
        name = self._status.name
        self._joystick = None
        self._release_all()
        self._status = GamepadStatus(
            False, "", None, self._status.last_command, self._status.last_command_s
        )
        self._on_connection(False, name)
        # another pad may already be plugged in: it becomes the active one
        if pygame.joystick.get_count() > 0:
            self._attach(0)

    def _button_down(self, button: int) -> None:
        self._pressed.add(button)
        now = self._clock()
        in_combo = False
        for combo in self._mapping.combos:
            if button in combo.buttons:
                in_combo = True
                if combo.buttons <= self._pressed and combo not in self._combo_since:
                    self._combo_since[combo] = now
                    if combo.hold_s == 0.0:
                        self._combo_fired.add(combo)
                        self._emit(combo.command, now)
        command = self._mapping.buttons.get(button)
        if command is not None and not (in_combo and len(self._pressed) > 1):
            self._emit(command, now)

    def _button_up(self, button: int) -> None:
        self._pressed.discard(button)
        for combo in list(self._combo_since):
            if button in combo.buttons:
                del self._combo_since[combo]
                self._combo_fired.discard(combo)

    def _axis(self, axis: int, value: float) -> None:
        magnitude = abs(value)
        for binding in self._mapping.axes:
            if binding.axis != axis:
                continue
            if magnitude < self._mapping.dead_zone:
                self._axis_armed[binding] = True
            elif (
                self._axis_armed[binding]
                and magnitude >= self._mapping.threshold
                and value * binding.direction > 0
            ):
                self._axis_armed[binding] = False
                self._emit(binding.command, self._clock())

    def _emit(self, command: Command, now: float) -> None:
        self._status = GamepadStatus(
            self._status.connected, self._status.name, self._status.instance_id, command, now
        )
        self._on_command(command, now)


class GamepadThread:
    """Runs pygame and a `GamepadReader` in a daemon thread at `rate_hz`. The pad counts as
    lost, `on_connection(False, why)`, when the reader drops input after a gap, or when a
    watchdog, itself on time, finds it has not polled for `timeout_s` (stalled, or dead of
    an exception: a hold-up of the whole process is neither);
    `on_connection(True, name)` follows once it polls again (which, like a reconnect, sends
    nothing by itself). A dead reader stays a fault for the rest of the session."""

    def __init__(
        self,
        mapping: GamepadMapping,
        on_command: CommandSink,
        on_connection: ConnectionSink,
        rate_hz: float = 100.0,
        timeout_s: float = DEFAULT_STALE_AFTER_S,
    ) -> None:
        if timeout_s < MIN_TIMEOUT_POLLS / rate_hz:
            raise ValueError(
                f"gamepad timeout {timeout_s} s: allowed ≥ {MIN_TIMEOUT_POLLS / rate_hz:g} s "
                f"({MIN_TIMEOUT_POLLS} polls at {rate_hz:g} Hz)"
            )
        self._mapping, self._on_command, self._on_connection = mapping, on_command, on_connection
        self._period_s = 1.0 / rate_hz
        self._timeout_s = timeout_s
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._reader: GamepadReader | None = None
        self._polled_s = time.monotonic()
        self._lock = threading.Lock()
        self._silent = False  # a silence was reported and the reader has not polled since
        self._fault = ""
        self._thread = threading.Thread(target=self._run, name="gamepad", daemon=True)
        self._watchdog = threading.Thread(target=self._watch, name="gamepad-watch", daemon=True)

    @property
    def status(self) -> GamepadStatus:
        if self._reader is None:
            return GamepadStatus(connected=False, fault=self._fault)
        status = self._reader.status
        return replace(status, fault=self._fault) if self._fault else status

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(5.0)
        self._watchdog.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        if self._watchdog.is_alive():
            self._watchdog.join(2.0)

    def _run(self) -> None:
        pygame.init()
        pygame.joystick.init()
        self._reader = GamepadReader(
            self._mapping,
            self._on_command,
            self._on_connection,
            stale_after_s=self._timeout_s,
            on_stale=lambda gap_s: self._silence(f"reader paused {gap_s:.1f} s, input dropped"),
        )
        self._polled_s = time.monotonic()
        self._ready.set()
        try:
            while not self._stop.is_set():
                self._reader.poll()
                self._polled_s = time.monotonic()
                self._polling_again()
                time.sleep(self._period_s)
        except Exception as exc:  # the watchdog reports it: the pad is gone for this session
            self._fault = f"reader failed {time.strftime('%H:%M:%S')}: {exc!r}"
            LOG.exception("gamepad reader failed")
        finally:
            pygame.quit()

    def _watch(self) -> None:
        """Every timeout/5: is the reader silent? A look that itself came late only means
        the whole process was held up (load, a machine pause), not the reader: the reader
        gets one look on time to show it polls again."""
        step_s = self._timeout_s / 5
        due_s = time.monotonic() + step_s
        while not self._stop.wait(max(0.0, due_s - time.monotonic())):
            now = time.monotonic()
            on_time = now - due_s < step_s
            due_s = now + step_s
            try:
                if on_time and now - self._polled_s > self._timeout_s:
                    self._silence(f"reader silent since {time.strftime('%H:%M:%S')}")
            except Exception:  # keep watching: the next check may still get through
                LOG.exception("gamepad watchdog")

    def _silence(self, why: str) -> None:
        """Report the pad lost once per silence (from either thread); a report that fails
        is tried again at the watchdog's next look."""
        with self._lock:
            if self._silent:
                return
            self._fault = self._fault or why
            status = self._reader.status if self._reader is not None else None
            if status is not None and status.connected:
                try:
                    self._on_connection(False, f"{status.name} ({self._fault})")
                except Exception:
                    LOG.exception("reporting the gamepad lost")
                    return
            self._silent = True

    def _polling_again(self) -> None:
        with self._lock:
            if not self._silent:
                return
            self._silent, self._fault = False, ""
            status = self._reader.status
            if status.connected:
                try:
                    self._on_connection(True, status.name)
                except Exception:  # a note only: nothing resumes by itself anyway
                    LOG.exception("reporting the gamepad back")
