"""The lockstep multilift simulator's parts, without PX4: the quadrotors, the world with its
cables and batteries, the sensor messages and the lockstep over TCP."""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

import groundstation.sitl.hil.lockstep as lockstep_module
from groundstation.geo import GeoOrigin
from groundstation.mock.battery import LipoParams
from groundstation.mock.physics import hover_formation_ned
from groundstation.model import GRAVITY_MPS2, PayloadParams
from groundstation.sitl.hil.lockstep import Lockstep, Px4SimLink
from groundstation.sitl.hil.quadrotor import QuadrotorParams, Quadrotors, quaternion_to_rotation
from groundstation.sitl.hil.sensors import GaussMarkov, GpsNoise, Sensors
from groundstation.sitl.hil.simulator import battery_message
from groundstation.sitl.hil.world import LOCKSTEP_DT_S, MultiliftWorld, WorldParams

P = QuadrotorParams()
HOVER_CMD = P.vehicle.mass_kg * GRAVITY_MPS2 / P.vehicle.max_thrust_n  # thrust ∝ command


def test_a_quadrotor_at_the_hover_command_holds_and_one_rotor_pair_turns_it():
    """Airborne at the hover command (mass·g / T_max) a vehicle stays put; more thrust on
    the right-hand rotors (1 and 3: y > 0 in PX4's airframe 10016) rolls it left, and the
    counter-clockwise pair (km > 0) turns it to positive yaw."""
    quads = Quadrotors(np.array([[0.0, 0.0, -5.0]]))
    quads.state.rotor_thrust_n[:] = HOVER_CMD * P.rotor_max_thrust_n
    for _ in range(250):
        quads.step(LOCKSTEP_DT_S, np.full((1, 4), HOVER_CMD), np.zeros((1, 3)))
    assert np.allclose(quads.state.pos_ned_m, [[0, 0, -5]], atol=0.05)
    right = np.array([[1.1, 1.0, 1.0, 1.1]]) * HOVER_CMD
    for _ in range(10):
        quads.step(LOCKSTEP_DT_S, right, np.zeros((1, 3)))
    assert quads.state.omega_body_radps[0, 0] < -0.1  # roll to the left
    ccw = np.array([[1.1, 1.1, 0.9, 0.9]]) * HOVER_CMD
    quads.state.omega_body_radps[:] = 0.0
    for _ in range(10):
        quads.step(LOCKSTEP_DT_S, ccw, np.zeros((1, 3)))
    assert quads.state.omega_body_radps[0, 2] > 0.01


def test_a_grounded_vehicle_rests_and_its_imu_reads_gravity():
    """Motors off on the ground: no motion, and the accelerometer reads −g along body z
    (specific force), the gyroscope zero, within the sensor noise."""
    quads = Quadrotors(np.zeros((1, 3)))
    for _ in range(50):
        quads.step(LOCKSTEP_DT_S, np.zeros((1, 4)), np.zeros((1, 3)))
    s = quads.state
    assert np.allclose(s.pos_ned_m, 0.0) and np.allclose(s.vel_ned_mps, 0.0)
    rot = quaternion_to_rotation(s.quat_wxyz)[0]
    msg = Sensors(GeoOrigin()).hil_sensor(
        1, rot, s.acc_ned_mps2[0], s.omega_body_radps[0], s.pos_ned_m[0], True
    )
    assert msg.zacc == pytest.approx(-GRAVITY_MPS2, abs=0.3)
    assert abs(msg.xacc) < 0.3 and abs(msg.xgyro) < 0.03
    assert msg.abs_pressure == pytest.approx(1013.25 * (1 - 2.25577e-5 * 488) ** 5.25588, abs=0.1)


def test_the_cables_pull_the_vehicles_and_the_batteries_pay_for_it():
    """Four vehicles holding the payload up at their formation: each cable carries about
    the model's hover tension and pulls its vehicle toward the payload; the vehicles that
    carry it draw more current than one that hovers alone."""
    params = PayloadParams()
    world = MultiliftWorld(hover_formation_ned(params, (0.0, 0.0, 0.0)))
    s = world.quads.state
    s.pos_ned_m[:, 2] = -2.5
    world.payload.state.payload_x[2] = (
        -2.5 + params.cable_length_m * np.cos(params.cone_angle_rad) + 0.005
    )
    cmd = np.full((4, 4), HOVER_CMD * 1.13)
    s.rotor_thrust_n[:] = cmd * P.rotor_max_thrust_n
    armed = np.ones(4, bool)
    for _ in range(500):  # 2 s
        world.step(cmd, armed)
        s.pos_ned_m[:, 2] = -2.5  # the vehicles held at their height: the payload hangs
        s.vel_ned_mps[:] = 0.0
    pull = world.cable_pull_ned_n()
    assert world.tension_n == pytest.approx([params.hover_tension_n()] * 4, rel=0.1)
    to_payload = world.payload.state.payload_x[0:3] - s.pos_ned_m
    assert all(np.dot(p, d) > 0 for p, d in zip(pull, to_payload, strict=True))
    alone = MultiliftWorld(np.zeros((1, 3)), WorldParams(payload=None))
    alone.quads.state.rotor_thrust_n[:] = HOVER_CMD * P.rotor_max_thrust_n
    for _ in range(500):
        alone.step(np.full((1, 4), HOVER_CMD), np.ones(1, bool))
    loaded, single = world.batteries[0], alone.batteries[0]
    assert loaded.current_a > single.current_a > 5.0
    assert loaded.soc < 1.0 and loaded.voltage_v < 12.6


def test_battery_status_carries_cells_current_and_time_left():
    """What PX4's MAVLink receiver reads: cell voltages in mV (unused 65535), current in cA,
    remaining %, and a time to empty (PX4 drops it, but it must never say 0 s)."""
    world = MultiliftWorld(np.zeros((1, 3)), WorldParams(payload=None))
    for _ in range(30):
        world.step(np.full((1, 4), 0.45), np.ones(1, bool))
    b = world.batteries[0]
    msg = battery_message(b, 3, LipoParams().capacity_ah)
    assert msg.voltages[:3] == [int(b.voltage_v / 3 * 1000)] * 3 and msg.voltages[3] == 65535
    assert msg.current_battery == round(b.current_a * 100) > 500
    assert msg.battery_remaining == round(b.soc * 100) and msg.time_remaining > 600


def record_lockstep_waits(monkeypatch) -> list[list]:
    """The links of each wait the lockstep's steps make (a select with a timeout), appended
    as they happen: what a step waited on, whatever the wall time it took."""
    waits_on: list[list] = []

    def recorded_select(rlist, wlist, xlist, timeout):
        if timeout:
            waits_on.append(list(rlist))
        return select.select(rlist, wlist, xlist, timeout)

    monkeypatch.setattr(lockstep_module, "select", SimpleNamespace(select=recorded_select))
    return waits_on


def test_the_lockstep_waits_for_each_answer_and_not_for_a_silent_client(monkeypatch):
    """Over real TCP on port 4560 + i: a client that answers every HIL_SENSOR with
    HIL_ACTUATOR_CONTROLS gets its motor outputs into the step, each step waiting for its
    answer; a client that has never answered is not waited for (every wait of the step's is on
    the answering link alone). The stall timeout is long here: an answer late on a loaded
    machine is waited for, and the silent client is left out whatever the timeout."""
    monkeypatch.setattr(lockstep_module, "STALL_TIMEOUT_S", 60.0)
    waits_on = record_lockstep_waits(monkeypatch)
    instances = [41, 42]
    links = [Px4SimLink(i) for i in instances]
    lockstep = Lockstep(links)
    clients = [socket.create_connection(("127.0.0.1", link.port)) for link in links]
    stop = threading.Event()

    def answer(sock: socket.socket) -> None:
        mav = mavlink.MAVLink(None, 1, 1)
        parser = mavlink.MAVLink(None, 1, 1)
        while not stop.is_set():
            try:
                data = sock.recv(4096)
            except OSError:  # closed at the end of the test
                return
            if not data:
                return
            for msg in parser.parse_buffer(data) or ():
                if msg.get_type() == "HIL_SENSOR":
                    reply = mavlink.MAVLink_hil_actuator_controls_message(
                        msg.time_usec, [0.5, 0.5, 0.5, 0.5] + [0.0] * 12, 129, 1
                    )
                    sock.sendall(reply.pack(mav))

    worker = threading.Thread(target=answer, args=(clients[0],), daemon=True)
    worker.start()
    try:
        deadline = time.monotonic() + 10.0
        while not all(lockstep.connected()) and time.monotonic() < deadline:
            time.sleep(0.01)
        sensors = Sensors(GeoOrigin())

        def step(k: int) -> float:
            msg = sensors.hil_sensor(
                1000 * (k + 1), np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), False
            )
            return lockstep.exchange([[msg], [msg]])

        k = 0
        while not links[0].in_lockstep and time.monotonic() < deadline:  # its first answer
            step(k)
            k += 1
            time.sleep(0.01)
        while links[0].answers < k and time.monotonic() < deadline:  # one per step sent
            time.sleep(0.01)
            links[0].read()
        assert links[0].answers == k
        waits_on.clear()
        for j in range(20):
            step(k + j)
        assert links[0].answers == k + 20  # each step waited for its answer
        assert waits_on and all(w == [links[0]] for w in waits_on)  # never for the silent one
        assert links[0].armed and links[0].motor_cmd.tolist() == [0.5] * 4
        assert links[1].answers == 0 and not links[1].in_lockstep
    finally:
        stop.set()
        for c in clients:
            c.close()
        lockstep.close()


# EKF2's GPS checks (PX4 752ecd3d, gnss_checks.cpp and its parameter defaults): before the
# first fusion, while the vehicle stands still, fix type, satellites, reported accuracy, and
# the position's drift rate and the velocity, each low-passed over 10 s.
EKF2_REQ_FIX, EKF2_REQ_NSATS, EKF2_REQ_EPH, EKF2_REQ_EPV = 3, 6, 3.0, 5.0
EKF2_REQ_HDRIFT, EKF2_REQ_VDRIFT, DRIFT_FILTER_S = 0.1, 0.2, 10.0


def _receiver_track(sensors: Sensors, seconds: float, receiver: int = 0):
    """HIL_GPS of a vehicle parked at the origin, at the simulator's 10 Hz: the messages
    and their positions (local NED m)."""
    o = sensors.origin
    msgs = [
        sensors.hil_gps(k * 100_000, np.zeros(3), np.zeros(3), receiver)
        for k in range(1, int(seconds * 10) + 1)
    ]
    pos = np.array([o.to_local(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3) for m in msgs])
    return msgs, pos


def test_a_parked_receiver_passes_ekf2s_gps_checks_every_time():
    """What PX4's simulator_mavlink reads from HIL_GPS passes EKF2's initial checks: a 3D
    fix, 16 satellites, the accuracy the receiver's error has (eph/epv in cm), velocity and
    ground speed in cm/s; and its slowly wandering position, parked, stays inside EKF2's
    drift limits through EKF2's own 10 s filter over two minutes, for every one of 20 seeds
    (a drift failure holds the first fix back 10 s each time)."""
    noise = GpsNoise()
    peak_h = peak_v = peak_speed = 0.0
    for seed in range(20):
        msgs, pos = _receiver_track(Sensors(GeoOrigin(), seed=seed), 120.0)
        m = msgs[0]
        assert m.fix_type >= EKF2_REQ_FIX and m.satellites_visible >= EKF2_REQ_NSATS
        assert m.eph == round(noise.eph_m * 100) <= EKF2_REQ_EPH * 100
        assert m.epv == round(noise.epv_m * 100) <= EKF2_REQ_EPV * 100
        vel = np.array([[v.vn, v.ve, v.vd] for v in msgs]) / 100.0
        assert all(abs(v.vel - math.hypot(v.vn, v.ve)) <= 1.5 for v in msgs)  # cm/s, rounded
        assert np.abs(vel).max() < 0.5 and vel.std(axis=0)[0] < 2 * noise.vel_hor_mps
        rate, speed, dt = np.zeros(3), np.zeros(2), 0.1
        c = dt / DRIFT_FILTER_S
        for k in range(1, len(pos)):
            rate = (pos[k] - pos[k - 1]) / dt * c + rate * (1 - c)
            speed = vel[k, :2] * c + speed * (1 - c)
            if k * dt > DRIFT_FILTER_S:  # the filter has filled
                peak_h = max(peak_h, math.hypot(*rate[:2]))
                peak_v = max(peak_v, abs(rate[2]))
                peak_speed = max(peak_speed, math.hypot(*speed))
    assert peak_h < EKF2_REQ_HDRIFT and peak_v < EKF2_REQ_VDRIFT, (peak_h, peak_v)
    assert peak_speed < EKF2_REQ_HDRIFT


def test_the_receivers_wander_as_much_as_they_report_and_share_one_sky():
    """Across many receivers switched on at random times: each one's error has the spread it
    reports (eph per horizontal axis, epv down); two receivers of one fleet share most of it
    (the sky's part), so they stand apart by only their own parts; over one second a
    receiver's error hardly moves, over its correlation times it does."""
    noise = GpsNoise()
    first, second, later = [], [], []
    for seed in range(300):
        sensors = Sensors(GeoOrigin(), seed=seed)
        first.append(sensors.gps.error_ned_m(0, 0.0))
        second.append(sensors.gps.error_ned_m(1, 0.0))
        later.append(sensors.gps.error_ned_m(0, 1.0))
    first, second, later = map(np.array, (first, second, later))
    assert first[:, :2].std(axis=0) == pytest.approx([noise.eph_m] * 2, rel=0.15)
    assert first[:, 2].std() == pytest.approx(noise.epv_m, rel=0.15)
    own = math.hypot(noise.own_hor_m, noise.white_hor_m) * math.sqrt(2)
    assert (first - second)[:, :2].std(axis=0) == pytest.approx([own] * 2, rel=0.15)
    assert np.corrcoef(first[:, 0], second[:, 0])[0, 1] > 0.8
    assert (later - first)[:, :2].std() < 3 * noise.white_hor_m  # white noise, little wander


def test_a_gauss_markov_error_steps_the_same_whatever_the_rate_it_is_read_at():
    """The receiver's slow parts are exact first-order Gauss–Markov steps: over Δ the change
    has variance 2σ²(1 − e^(−Δ/τ)), read once at Δ or in a hundred steps."""
    sigma, tau, span = 1.0, 60.0, 30.0
    expected = math.sqrt(2 * sigma**2 * (1 - math.exp(-span / tau)))
    for steps in (1, 100):
        changes = []
        for seed in range(400):
            gm = GaussMarkov([sigma], tau, np.random.default_rng(seed))
            start = gm.at(0.0).copy()
            for k in range(1, steps + 1):
                gm.at(span * k / steps)
            changes.append(float(gm.value[0] - start[0]))
        assert np.std(changes) == pytest.approx(expected, rel=0.12), steps


def test_each_barometer_drifts_slowly_and_the_magnetic_field_is_refused_far_from_px4s():
    """Two vehicles' barometers at one height read apart by their own slow drifts (white
    noise averaged out over a second); far from where the simulated field is PX4's, the
    sensors are refused rather than failing PX4's magnetometer checks in flight."""
    sensors = Sensors(GeoOrigin(), seed=3)

    def baro_alt(vehicle: int, t_s: float) -> float:
        msgs = [
            sensors.hil_sensor(
                round((t_s + k * 0.02) * 1e6),
                np.eye(3),
                np.zeros(3),
                np.zeros(3),
                np.zeros(3),
                True,
                vehicle,
            )
            for k in range(50)
        ]
        return float(np.mean([m.pressure_alt for m in msgs]))

    a, b = baro_alt(0, 0.0), baro_alt(1, 0.0)
    assert abs(a - b) > 0.02 and abs(a - 488.0) < 1.5
    assert abs(baro_alt(0, 1.0) - a) < 0.05  # one second on: the drift barely moved
    with pytest.raises(ValueError, match=r"magnetometer"):
        Sensors(GeoOrigin(52.0, 13.4, 34.0))
