"""The in-flight swing watch: told once when a cable swings over 3°, once when all settle."""

import math

import numpy as np
import pytest

from groundstation.mission.swing import SwingWatch


def test_a_swing_is_told_once_with_its_cable_and_frequency_then_its_end():
    watch, rate = SwingWatch(50.0), 50.0
    said = []
    for k in range(int(20 * rate)):  # the window fills at 200 ticks (3.98 s)
        t = k / rate
        amp = math.radians(6.0) if t < 10 else 0.0  # vehicle 3's angle swings for 10 s
        betas = np.array([0.6, 2.5, -2.5 + amp * math.sin(2 * math.pi * 1.5 * t), -0.6])
        if (note := watch.update(t, betas)) is not None:
            said.append((t, note))
    assert len(said) == 2, said
    (t_on, on), (t_off, off) = said
    assert 3.9 <= t_on < 5.1 and "vehicle3" in on and "1.50 Hz" in on, said
    assert 10.0 < t_off < 15.0 and "settled" in off and not watch.swinging, said


def test_a_steady_flight_says_nothing_and_a_reset_starts_the_window_again():
    watch = SwingWatch(50.0)
    notes = [watch.update(k / 50.0, np.array([0.6, 2.5, -2.5, -0.6])) for k in range(500)]
    assert notes == [None] * 500
    watch.reset()
    assert watch.update(10.0, np.zeros(4)) is None


def test_each_stay_ends_with_its_own_swing_and_payload_error():
    """HOVER 6 s with every angle swinging 1° at 0.8 Hz, FOLLOW_TRAJ 10 s with vehicle 2's
    swinging 6° at 1.5 Hz and the payload 0.05–0.08 m off, HOVER 3 s (too short for the
    measure), then LANDING: each long enough stay is summed up once, as it ends."""
    watch, rate = SwingWatch(50.0), 50.0
    said = []
    base = np.array([0.6, 2.5, -2.5, -0.6])
    schedule = [("HOVER", 6.0), ("FOLLOW_TRAJ", 10.0), ("HOVER", 3.0), ("LANDING", 2.0)]
    t = 0.0
    for state, duration_s in schedule:
        for _ in range(round(duration_s * rate)):
            betas, error_m = None, None
            if state == "HOVER":
                betas = base + math.radians(1.0) * math.sin(2 * math.pi * 0.8 * t)
                error_m = 0.01
            elif state == "FOLLOW_TRAJ":
                betas = base + np.array([0, math.radians(6.0) * math.sin(3 * math.pi * t), 0, 0])
                error_m = 0.05 + 0.03 * (t > 12.0)
            watch.watch(t, state, betas, error_m, lambda text, ok, t=t: said.append((t, text, ok)))
            t += 1.0 / rate
    stays = [(t, text, ok) for t, text, ok in said if " for " in text]
    assert len(stays) == 2, said
    (t_hover, hover, hover_ok), (t_follow, follow, follow_ok) = stays
    assert t_hover == pytest.approx(6.0) and hover_ok
    assert hover.startswith("HOVER for 6.0 s: sector angles swung at most 0.") and "0.75" in hover
    assert "payload error max 0.010 m, rms 0.010 m" in hover
    assert t_follow == pytest.approx(16.0) and not follow_ok
    assert follow.startswith("FOLLOW_TRAJ for 10.0 s") and "(vehicle2, 1.50 Hz)" in follow
    assert "payload error max 0.080 m" in follow
    swung = float(follow.split("at most ")[1].split("°")[0])
    assert 3.0 < swung < 6.0 / math.sqrt(2) + 0.1  # the sine's rms, less what the mean follows


def test_a_failing_measure_never_reaches_the_tick():
    watch, said = SwingWatch(50.0), []
    watch.watch(0.0, "HOVER", np.array([0.6, "x", 1.0, 2.0]), 0.0, lambda *a: said.append(a))
    assert said == []


def test_a_stay_whose_telling_fails_is_not_told_again_every_tick():
    watch, calls = SwingWatch(50.0), []

    def say(text, ok):
        calls.append(text)
        raise RuntimeError("the bus is gone")

    base = np.array([0.6, 2.5, -2.5, -0.6])
    for k in range(300):  # 6 s of HOVER, then LANDING
        watch.watch(k / 50.0, "HOVER", base, 0.01, say)
    for k in range(300, 350):
        watch.watch(k / 50.0, "LANDING", None, None, say)
    assert len(calls) == 1 and calls[0].startswith("HOVER for 6.0 s")
