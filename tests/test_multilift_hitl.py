"""The simulator's serial link to a PX4 in HITL mode, through a pseudo-terminal pair: the
simulator opens the pty's device as it would a flight controller's USB port, and the test
plays PX4 on the other end with pymavlink. Also the `--serial` flags' contract."""

from __future__ import annotations

import contextlib
import os
import select
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.process import MockChild
from groundstation.model import GRAVITY_MPS2
from groundstation.sitl.hil.gateway import GcsGateway
from groundstation.sitl.hil.lockstep import STALL_TIMEOUT_S, Lockstep, Px4SimLink
from groundstation.sitl.hil.quadrotor import QuadrotorParams
from groundstation.sitl.hil.sensors import Sensors
from groundstation.sitl.hil.serial_flag import SerialSpec
from groundstation.sitl.hil.simulator import MultiliftSimulator, main, parse_args
from groundstation.sitl.hil.transport import (
    BAUD_RATES,
    REOPEN_INTERVAL_S,
    SerialPort,
    TransportError,
)
from groundstation.sitl.hil.world import LOCKSTEP_DT_S, WorldParams
from tests.test_input_contract import FLAG_TEXT, PROPERTY
from tests.test_multilift_sim import record_lockstep_waits

P = QuadrotorParams()
HOVER_CMD = P.vehicle.mass_kg * GRAVITY_MPS2 / P.vehicle.max_thrust_n
ARMED = 128 | 1  # MAV_MODE_FLAG_SAFETY_ARMED | CUSTOM_MODE_ENABLED, as PX4 sends it
PX4_SYSID = 1


def pty_device() -> tuple[int, str]:
    """A pty pair: the master fd (PX4's end) and the slave's path (the simulator's device).
    The slave fd is closed: the simulator opens the device by its path, as a real one."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    return master, path


class HitlPx4:
    """PX4 in HITL mode at the master end of a pty: its HEARTBEAT every 0.1 s, a
    HIL_ACTUATOR_CONTROLS (`controls`, `mode`) for each HIL_SENSOR while `answering`; it
    records what the simulator sent."""

    def __init__(self, master: int, controls: list[float], mode: int = ARMED) -> None:
        self.fd = master
        self.controls, self.mode = list(controls), mode
        self.answering = True
        self.got: Counter[str] = Counter()
        self.sensor_times: list[int] = []
        self.messages: list = []
        self._mav = mavlink.MAVLink(None, PX4_SYSID, 1)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, msg) -> None:
        with self._lock, contextlib.suppress(OSError):
            os.write(self.fd, msg.pack(self._mav))

    def _run(self) -> None:
        beat_at = 0.0
        while not self._stop.is_set():
            if time.monotonic() - beat_at > 0.1:
                beat_at = time.monotonic()
                self.send(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3
                    )
                )
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.02)
                data = os.read(self.fd, 65536) if ready else b""
            except OSError:  # EIO: the simulator's end is not open (yet, or any more)
                time.sleep(0.02)
                continue
            for msg in self._parser.parse_buffer(data) or ():
                kind = msg.get_type()
                self.got[kind] += 1
                self.messages.append(msg)
                if kind == "HIL_SENSOR":
                    self.sensor_times.append(msg.time_usec)
                    if self.answering:
                        self.send(
                            mavlink.MAVLink_hil_actuator_controls_message(
                                msg.time_usec, self.controls + [0.0] * 12, self.mode, 15
                            )
                        )

    def unplug(self) -> None:
        self._stop.set()
        self._thread.join(2)
        os.close(self.fd)


@pytest.fixture
def px4_on_pty():
    made: list[HitlPx4] = []

    def make(controls, mode=ARMED):
        master, path = pty_device()
        px4 = HitlPx4(master, controls, mode)
        made.append(px4)
        return px4, path

    yield make
    for px4 in made:
        if not px4._stop.is_set():
            px4.unplug()


def gcs_socket() -> socket.socket:
    """The ground station's UDP socket (as MAVSDK's udpin://127.0.0.1:PORT)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    return sock


def wait_until(condition, step, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        step()
        time.sleep(0.001)
    return condition()


def test_a_hitl_px4_on_a_serial_port_flies_its_vehicle(px4_on_pty):
    """One HITL vehicle: PX4 answers each HIL_SENSOR with motor outputs above the hover
    command, armed; the simulated vehicle climbs on them. PX4 gets one HIL_SENSOR per 4 ms
    step of simulated time, HIL_GPS and vision poses, the simulator's HEARTBEAT, its battery
    from its own system ID (component MAV_COMP_ID_BATTERY) and the motion-capture origin, and
    never HIL_STATE_QUATERNION (its MAVLink receiver would publish it as the state)."""
    px4, device = px4_on_pty([HOVER_CMD * 1.3] * 4)
    gcs = gcs_socket()
    sim = MultiliftSimulator(
        [0],
        [[0.0, 0.0, 0.0]],
        WorldParams(payload=None),
        GeoOrigin(),
        "mocap",
        serial=[SerialSpec(1, device)],
        gcs_base_port=gcs.getsockname()[1],
    )
    link = sim.links[0]
    try:
        assert link.hitl and link.connected and link.port is None
        z = lambda: sim.world.quads.state.pos_ned_m[0, 2]  # noqa: E731
        assert wait_until(lambda: z() < -0.5, sim.step)
        assert link.armed and link.motor_cmd == pytest.approx([HOVER_CMD * 1.3] * 4, rel=1e-6)
        assert sim.world.quads.state.vel_ned_mps[0, 2] < 0.0  # still climbing
        steps = np.diff(px4.sensor_times)
        assert len(steps) > 100 and set(steps.tolist()) == {round(LOCKSTEP_DT_S * 1e6)}
        assert px4.got["HIL_STATE_QUATERNION"] == 0
        assert px4.got["HIL_GPS"] > 0 and px4.got["VISION_POSITION_ESTIMATE"] > 0
        beats = [m for m in px4.messages if m.get_type() == "HEARTBEAT"]
        assert beats and beats[0].type != mavlink.MAV_TYPE_GCS  # not a ground station to PX4
        battery = [m for m in px4.messages if m.get_type() == "BATTERY_STATUS"]
        assert battery and {(m.get_srcSystem(), m.get_srcComponent()) for m in battery} == {
            (PX4_SYSID, mavlink.MAV_COMP_ID_BATTERY)
        }
        assert battery[-1].current_battery > 500  # the climb draws current
        assert px4.got["SET_GPS_GLOBAL_ORIGIN"] == 1
        px4.controls, px4.mode = [0.0] * 4, 1  # disarmed
        assert wait_until(lambda: not link.armed, sim.step)
        assert link.motor_cmd.tolist() == [0.0] * 4
        assert sim.truth()["vehicles"][0]["link"] == f"{device} at 921600 baud"
    finally:
        sim.stop()
        gcs.close()


def test_the_lockstep_never_waits_for_a_serial_px4_and_its_motors_stop_when_it_stalls(
    px4_on_pty, monkeypatch
):
    """A SITL PX4 on TCP (answering each step) beside a HITL PX4 on a pty. The step waits
    for the SITL answer every time and never for the HITL one (every wait of the step's is
    on the SITL link alone); the HITL PX4 silent for STALL_TIMEOUT_S loses its motor outputs
    and armed state (as ESCs whose signal stops) while the SITL one stays in lockstep;
    answering again, it is back."""
    px4, device = px4_on_pty([0.625] * 4)
    waits_on = record_lockstep_waits(monkeypatch)
    tcp = Px4SimLink(45)
    serial = Px4SimLink(46, transport=SerialPort(device))
    lockstep = Lockstep([tcp, serial])
    client = socket.create_connection(("127.0.0.1", tcp.port))
    stop = threading.Event()

    def answer() -> None:
        mav, parser = mavlink.MAVLink(None, 2, 1), mavlink.MAVLink(None)
        while not stop.is_set():
            try:
                data = client.recv(4096)
            except OSError:
                return
            for msg in parser.parse_buffer(data) or ():
                if msg.get_type() == "HIL_SENSOR":
                    client.sendall(
                        mavlink.MAVLink_hil_actuator_controls_message(
                            msg.time_usec, [0.4] * 4 + [0.0] * 12, ARMED, 1
                        ).pack(mav)
                    )

    threading.Thread(target=answer, daemon=True).start()
    sensors = Sensors(GeoOrigin())
    k = [0]

    def step() -> float:
        k[0] += 1
        msg = sensors.hil_sensor(
            4000 * k[0], np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), False
        )
        return lockstep.exchange([[msg], [msg]])

    try:
        assert wait_until(lambda: all(lockstep.connected()), lambda: None)
        assert wait_until(lambda: tcp.in_lockstep and serial.in_lockstep, step)
        assert serial.motor_cmd.tolist() == [0.625] * 4 and serial.armed
        px4.answering = False  # the flight controller stalls
        stalled_at, before = time.monotonic(), tcp.answers
        waits_on.clear()
        steps = 0
        while time.monotonic() - stalled_at < 3 * STALL_TIMEOUT_S:
            step()
            steps += 1
            assert not serial.waited_for()
        assert waits_on and all(links == [tcp] for links in waits_on)  # never held up by it
        assert tcp.answers - before >= steps - 1 and tcp.in_lockstep  # SITL waited for each
        assert not serial.in_lockstep and not serial.armed
        assert serial.motor_cmd.tolist() == [0.0] * 4 and serial.connected
        px4.answering = True
        assert wait_until(lambda: serial.in_lockstep, step)
        assert serial.motor_cmd.tolist() == [0.625] * 4 and serial.armed
    finally:
        stop.set()
        client.close()
        lockstep.close()


def test_a_replugged_flight_controller_is_opened_again(px4_on_pty, tmp_path):
    """The device is a stable name (as /dev/serial/by-id/…) for a pty. Unplugged (the pty's
    far end closed, the name gone), the link drops it, names the missing device and looks for
    it again; plugged back (a new pty under the same name), it reopens it and PX4's motor
    outputs flow again."""
    px4, pts = px4_on_pty([0.5] * 4)
    device = tmp_path / "usb-Auterion_PX4_FMU_v6X.x_0-if00"
    device.symlink_to(pts)
    link = Px4SimLink(0, transport=SerialPort(str(device)))
    lockstep = Lockstep([link])
    sensors = Sensors(GeoOrigin())

    def step() -> None:
        lockstep.connected()
        msg = sensors.hil_sensor(1000, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), False)
        lockstep.exchange([[msg] if link.connected else []])

    try:
        assert wait_until(lambda: link.answers > 0, step)
        px4.unplug()
        device.unlink()
        assert wait_until(lambda: not link.connected, step)
        assert not link.armed and link.motor_cmd.tolist() == [0.0] * 4
        time.sleep(REOPEN_INTERVAL_S * 1.5)
        step()
        assert not link.connected
        assert str(device) in link.transport.problem and "no such device" in link.transport.problem
        px4, pts = px4_on_pty([0.75] * 4)  # plugged back in
        device.symlink_to(pts)
        assert wait_until(lambda: link.motor_cmd.tolist() == [0.75] * 4, step)
        assert link.connected and link.transport.opens == 2 and link.transport.problem == ""
    finally:
        lockstep.close()


def test_the_ground_station_reaches_the_hitl_px4_through_the_gateway(px4_on_pty):
    """PX4's own traffic reaches the ground station's UDP port as PX4 sent it (not the motor
    outputs, which are the simulator's); what the ground station sends reaches PX4. PX4's
    TIMESYNC requests are answered by the simulator from its clock (the vision poses' time),
    and the ground station's TIMESYNC answers never reach PX4."""
    px4, device = px4_on_pty([0.5] * 4)
    gcs = gcs_socket()
    link = Px4SimLink(0, transport=SerialPort(device), gateway=GcsGateway(gcs.getsockname()[1]))
    lockstep = Lockstep([link])
    sensors = Sensors(GeoOrigin())
    gcs_mav, gcs_parser = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None)
    heard: Counter[str] = Counter()
    to_px4 = [None]

    def step() -> None:
        msg = sensors.hil_sensor(8_000_000, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), False)
        lockstep.exchange([[msg]])
        with contextlib.suppress(TimeoutError):
            data, to_px4[0] = gcs.recvfrom(65536)
            for m in gcs_parser.parse_buffer(data) or ():
                heard[(m.get_type(), m.get_srcSystem())] += 1

    try:
        assert wait_until(lambda: heard[("HEARTBEAT", PX4_SYSID)] > 0, step)
        assert heard[("HIL_ACTUATOR_CONTROLS", PX4_SYSID)] == 0 and link.answers > 0
        arm = mavlink.MAVLink_command_long_message(
            PX4_SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        gcs.sendto(arm.pack(gcs_mav), to_px4[0])
        gcs.sendto(mavlink.MAVLink_timesync_message(5, 7).pack(gcs_mav), to_px4[0])  # answer
        assert wait_until(lambda: px4.got["COMMAND_LONG"] == 1, step)
        px4.send(mavlink.MAVLink_timesync_message(0, 123_456))  # PX4 asks for the time
        answered = lambda: [m for m in px4.messages if m.get_type() == "TIMESYNC"]  # noqa: E731
        assert wait_until(lambda: answered(), step)
        got = [(m.tc1, m.ts1) for m in answered()]
        assert got == [(8_000_000_000, 123_456)]  # the simulator's clock, in ns
        for _ in range(20):
            step()
        assert heard[("TIMESYNC", PX4_SYSID)] == 0  # the request was the simulator's to answer
        assert link.gateway.to_gcs > 0 and link.gateway.from_gcs == 1
    finally:
        lockstep.close()
        gcs.close()


def test_a_serial_port_that_cannot_be_opened_is_named(tmp_path, capsys):
    """Missing, not a serial port, or held by another program (QGroundControl): the error
    names the device and the cause; the simulator process exits 1 saying so."""
    missing = str(tmp_path / "ttyACM9")
    with pytest.raises(TransportError, match=f"{missing}: no such device"):
        SerialPort(missing)
    plain = tmp_path / "not-a-tty"
    plain.write_text("")
    with pytest.raises(TransportError, match="not a serial port"):
        SerialPort(str(plain))
    master, slave = os.openpty()
    path = os.ttyname(slave)
    holder = subprocess.Popen(["sleep", "30"], stdin=slave)
    os.close(slave)
    try:
        cmdline = Path(f"/proc/{holder.pid}/cmdline")
        deadline = time.monotonic() + 10.0
        while cmdline.read_bytes() != b"sleep\x0030\x00":  # Popen returns before the exec
            assert time.monotonic() < deadline, cmdline.read_bytes()
            time.sleep(0.01)
        with pytest.raises(TransportError, match=rf"held by PID {holder.pid} \(sleep 30\)"):
            SerialPort(path)
    finally:
        holder.kill()
        holder.wait()
        os.close(master)
    argv = [
        "--instances",
        "0",
        "--spawn-ned",
        "[[0, 0]]",
        "--no-payload",
        "--serial",
        f"vehicle1={missing}",
    ]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert f"--serial vehicle1: {missing}: no such device" in err and "Traceback" not in err


def test_the_simulator_process_serves_a_bench_pixhawk_and_waits_out_a_replug(px4_on_pty, tmp_path):
    """`python -m groundstation.sitl.hil … --serial vehicle1=DEVICE`, the bench case: the
    vehicle flies on the PX4's motor outputs; unplugged, the status line names the device
    and the vehicle's link is down; plugged back, it is up again and flying."""
    px4, pts = px4_on_pty([HOVER_CMD * 1.2] * 4)
    device = tmp_path / "usb-Auterion_PX4_FMU_v6X.x_0-if00"
    device.symlink_to(pts)
    gcs = gcs_socket()
    args = [
        sys.executable,
        "-m",
        "groundstation.sitl.hil",
        "--instances",
        "0",
        "--spawn-ned",
        "[[0, 0]]",
        "--no-payload",
        "--serial",
        f"vehicle1={device}",
        "--gcs-base-port",
        str(gcs.getsockname()[1]),
        "--status-interval",
        "0.2",
        "--exit-with-parent",
    ]
    sim = MockChild(args).start()
    vehicle = lambda: sim.truth()["vehicles"][0]  # noqa: E731
    try:
        assert wait_until(lambda: vehicle()["pos_ned_m"][2] < -0.3, lambda: time.sleep(0.05))
        v = vehicle()
        assert v["connected"] and v["armed"] and v["link"] == f"{device} at 921600 baud"
        px4.unplug()
        device.unlink()
        assert wait_until(lambda: not vehicle()["connected"], lambda: time.sleep(0.05))
        gone = f"{device}: no such device"
        assert wait_until(lambda: any(gone in line for line in sim.lines), lambda: None)
        px4, pts = px4_on_pty([HOVER_CMD * 1.2] * 4)
        device.symlink_to(pts)
        assert wait_until(
            lambda: vehicle()["connected"] and vehicle()["armed"], lambda: time.sleep(0.05)
        )
        assert sim.alive()
    finally:
        assert sim.stop() == 0
        gcs.close()


# ---------------------------------------------------------------- the flags

FOUR = ["--instances", "0,1,2,3", "--spawn-ned", "[[0,0],[2,0],[0,2],[2,2]]"]
DEVICES = [
    "/dev/ttyACM0",
    "/dev/serial/by-id/usb-Auterion_PX4_FMU_v6X.x_0-if00",
    "/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0",
    "ttyACM0",
    "",
    "/dev/tty\x00S0",
    "/dev/tty\nS0",
    "/",
]
SERIAL_TEXT = st.one_of(
    st.builds(
        lambda k, dev, baud: f"vehicle{k}={dev}{baud}",
        st.integers(-2, 20) | st.sampled_from([0, 4, 5, 16, 17, 10**9]),
        st.sampled_from(DEVICES),
        st.sampled_from(["", ":", ":921600", ":57600", ":0", ":921601", ":99999999999", ":x"])
        | st.integers(-10, 5_000_000).map(lambda b: f":{b}"),
    ),
    st.text(max_size=30),
)


@PROPERTY
@given(text=SERIAL_TEXT)
def test_serial_flag(text, capsys):
    """`--serial`: vehicle1 to vehicle4 of four instances, an absolute device path, a baud
    termios can set; anything else exits 2 naming the flag and what is allowed."""
    try:
        args = parse_args([*FOUR, f"--serial={text}"])
    except SystemExit as exc:
        err = capsys.readouterr().err
        assert exc.code == 2 and "argument --serial" in err and "allowed" in err, err
        assert "Traceback" not in err
        return
    (spec,) = args.serial
    assert 1 <= spec.vehicle <= 4 and spec.device.startswith("/") and spec.device.isprintable()
    assert spec.baud in BAUD_RATES


@PROPERTY
@given(text=FLAG_TEXT)
def test_gcs_base_port_flag(text, capsys):
    """`--gcs-base-port`: an integer port leaving room for the highest instance (9 here)."""
    argv = ["--instances", "9", "--spawn-ned", "[[0,0]]", "--serial", "vehicle1=/dev/ttyACM0"]
    try:
        args = parse_args([*argv, f"--gcs-base-port={text}"])
    except SystemExit as exc:
        err = capsys.readouterr().err
        assert exc.code == 2 and "argument --gcs-base-port" in err and "Traceback" not in err
        return
    assert isinstance(args.gcs_base_port, int) and 1 <= args.gcs_base_port <= 65535 - 9


@pytest.mark.parametrize(
    ("extra", "flag", "says"),
    [
        (["--serial", "vehicle5=/dev/ttyACM0"], "--serial", "allowed vehicle1 to vehicle4"),
        (
            ["--serial", "vehicle1=/dev/ttyACM0", "--serial", "vehicle1=/dev/ttyACM1"],
            "--serial",
            "each vehicle at most once",
        ),
        (
            ["--serial", "vehicle1=/dev/ttyACM0", "--serial", "vehicle2=/dev/ttyACM0:57600"],
            "--serial",
            "each device at most once",
        ),
        (["--serial", "vehicle1=/dev/ttyACM0", "--speed", "0"], "--speed", "allowed 1 with"),
    ],
    ids=["no such vehicle", "vehicle twice", "device twice", "unpaced"],
)
def test_bad_serial_combinations_exit_2(extra, flag, says, capsys):
    with pytest.raises(SystemExit) as exc:
        parse_args([*FOUR, *extra])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"argument {flag}" in err and says in err, err
