"""PX4's simulator links and the lockstep over all of them.

Each PX4 is reached through a transport (:mod:`.transport`): PX4 SITL instance i as the TCP
client of port 4560 + i, accepted whenever it comes (again after a restart), or PX4 on a flight
controller in HITL mode through its serial port, reopened after a replug. PX4 SITL's clock
advances only with the HIL_SENSOR messages it is sent, and it answers each with one
HIL_ACTUATOR_CONTROLS once its modules have run. :class:`Lockstep` sends one step's messages to
every connected PX4 and then waits for every PX4 in lockstep to answer before the physics moves
on. A PX4 that has never answered (still booting) or has not answered for
:data:`STALL_TIMEOUT_S` is not waited for (a dead or stopped PX4 must not stop the others); it
rejoins with its next answer.

A HITL PX4 runs on its flight controller's clock and streams HIL_ACTUATOR_CONTROLS at up to
200 Hz (PX4's `Mavlink::set_hil_enabled`), answering no step in particular: it is never waited
for, each step takes its latest motor outputs, and silent for :data:`STALL_TIMEOUT_S` its
motors stop, as ESCs whose signal stops. Its link carries no HIL_STATE_QUATERNION: on a flight
controller PX4's MAVLink receiver publishes that message as the vehicle's attitude and
position, beside its estimator's. The simulator answers its TIMESYNC requests, sends it a
HEARTBEAT every second (PX4's USB autostart looks for one) and bridges the rest of the port's
traffic to the ground station (:mod:`.gateway`).
"""

from __future__ import annotations

import select
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.sitl.hil.gateway import GcsGateway
from groundstation.sitl.hil.transport import SerialPort, TcpServer

SIMULATOR_BASE_PORT = 4560
STALL_TIMEOUT_S = 0.5
HEARTBEAT_INTERVAL_S = 1.0  # the simulator's HEARTBEAT on a HITL link
ARMED_FLAG = 128  # HIL_ACTUATOR_CONTROLS.mode: MAV_MODE_FLAG_SAFETY_ARMED
SIMULATOR_SYSID, SIMULATOR_COMPID = 1, 51
NOT_ON_HITL = {mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION}  # PX4 would take it as its state


class Px4SimLink:
    """The simulator side of one PX4's link: PX4 SITL on TCP 4560 + `instance` by default, or
    the given `transport` (a :class:`~.transport.SerialPort` for HITL, with the ground
    station's `gateway`)."""

    def __init__(
        self,
        instance: int,
        host: str = "127.0.0.1",
        transport: TcpServer | SerialPort | None = None,
        gateway: GcsGateway | None = None,
    ) -> None:
        self.instance = instance
        self.transport = transport or TcpServer(SIMULATOR_BASE_PORT + instance, host)
        self.port = self.transport.port
        self.hitl = not self.transport.lockstep
        self.gateway = gateway
        self._mav = mavlink.MAVLink(None, SIMULATOR_SYSID, SIMULATOR_COMPID)
        self._mav.robust_parsing = True
        self.motor_cmd = np.zeros(4)  # the last HIL_ACTUATOR_CONTROLS, motors 1–4
        self.armed = False
        self.in_lockstep = False  # answered, and not stalled since
        self.awaiting = False  # a HIL_SENSOR went out that has no answer yet
        self.answers = 0
        self.heartbeats = 0  # PX4's own, heard on this link (HITL)
        self._sent_at = self._answered_at = 0.0
        self._heartbeat_at = 0.0
        self._clock_us = 0  # the time of the last HIL_SENSOR sent: the simulator's clock

    @property
    def connected(self) -> bool:
        return self.transport.connected

    def fileno(self) -> int:
        return self.transport.fileno()

    def connect(self) -> bool:
        """Take PX4's connection (TCP) or reopen its device (serial); whether connected. A
        new connection starts afresh (a restarted PX4 has answered nothing yet)."""
        opens = self.transport.opens
        connected = self.transport.connect()
        if self.transport.opens != opens:
            self._reset()
        return connected

    def _reset(self) -> None:
        self.in_lockstep = self.awaiting = self.armed = False
        self.motor_cmd = np.zeros(4)

    def close_connection(self) -> None:
        self.transport.drop()
        self._reset()

    def send(self, messages: list) -> None:
        """Send messages (HIL_SENSOR last: PX4 SITL answers it once the step is done)."""
        if not self.transport.connected:
            return
        if self.hitl:
            messages = [m for m in messages if m.get_msgId() not in NOT_ON_HITL]
            if time.monotonic() - self._heartbeat_at >= HEARTBEAT_INTERVAL_S:
                self._heartbeat_at = time.monotonic()
                messages = [
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GENERIC,
                        mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink.MAV_STATE_ACTIVE,
                        3,
                    ),
                    *messages,
                ]
        for m in messages:
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_SENSOR:
                self._clock_us = m.time_usec
        if not self.send_raw(b"".join(m.pack(self._mav) for m in messages)):
            return
        self.awaiting = True
        self._sent_at = time.monotonic()

    def send_raw(self, data: bytes) -> bool:
        """Bytes to PX4 as they are; False when the link has gone (its state reset)."""
        if self.transport.write(data):
            return True
        self._reset()
        return False

    def read(self) -> None:
        """Take what PX4 sent: its motor outputs and armed state (and, on a HITL link, pass
        the rest to the ground station and its answers back)."""
        data = self.transport.read()
        if data is None:
            self._reset()
            return
        for msg in self._mav.parse_buffer(data) or ():
            self._take(msg)
        if self.gateway is not None and self.transport.connected:
            from_gcs = self.gateway.poll()
            if from_gcs:
                self.send_raw(from_gcs)

    def _take(self, msg) -> None:
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            self.motor_cmd = np.array(msg.controls[:4])
            self.armed = bool(msg.mode & ARMED_FLAG)
            self.awaiting = False
            self.in_lockstep = True
            self.answers += 1
            self._answered_at = time.monotonic()
            return
        if not self.hitl or msg_id < 0:  # BAD_DATA has no id
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.heartbeats += 1
        if msg_id == mavlink.MAVLINK_MSG_ID_TIMESYNC and msg.tc1 == 0:  # PX4 asks our time
            answer = mavlink.MAVLink_timesync_message(self._clock_us * 1000, msg.ts1)
            self.send_raw(answer.pack(self._mav))
            return
        if self.gateway is not None:
            self.gateway.forward(msg)

    def waited_for(self) -> bool:
        """Whether the step must wait for this PX4's answer (it is in lockstep). A HITL PX4
        never is; silent for :data:`STALL_TIMEOUT_S`, its motors stop."""
        now = time.monotonic()
        if self.hitl:
            if self.in_lockstep and now - self._answered_at > STALL_TIMEOUT_S:
                self._reset()
            return False
        if self.in_lockstep and self.awaiting and now - self._sent_at > STALL_TIMEOUT_S:
            self.in_lockstep = False
        return self.transport.connected and self.in_lockstep and self.awaiting

    def close(self) -> None:
        self._reset()
        self.transport.close()
        if self.gateway is not None:
            self.gateway.close()


class OnLinkSide:
    """A HITL PX4's side link: its battery and the motion-capture origin go on its serial link
    itself (PX4's MAVLink instance there takes them), from the vehicle's system ID and
    component MAV_COMP_ID_BATTERY, once PX4's heartbeat has been heard."""

    def __init__(self, link: Px4SimLink, sysid: int) -> None:
        self.link = link
        self.sysid = sysid
        self._mav = mavlink.MAVLink(None, sysid, mavlink.MAV_COMP_ID_BATTERY)

    @property
    def heartbeats(self) -> int:
        return self.link.heartbeats

    def poll(self) -> None:
        """Nothing to read: the lockstep reads the link."""

    def send(self, msg) -> None:
        if self.link.heartbeats and self.link.connected:
            self.link.send_raw(msg.pack(self._mav))

    def close(self) -> None:
        """The link is the lockstep's to close."""


class Lockstep:
    """One step over all links: send, then wait for every PX4 in lockstep to answer."""

    def __init__(self, links: list[Px4SimLink]) -> None:
        self.links = links

    def connected(self) -> list[bool]:
        return [link.connect() for link in self.links]

    def exchange(self, messages: list[list]) -> float:
        """Send each link its messages and wait for the answers; the wait in s."""
        for link, msgs in zip(self.links, messages, strict=True):
            if link.connected and msgs:
                link.send(msgs)
        start = time.monotonic()
        while True:
            pending = [link for link in self.links if link.waited_for()]
            if not pending:
                break
            ready, _, _ = select.select(pending, [], [], 0.05)
            for link in ready:
                link.read()
        for link in self.links:  # PX4s not waited for (booting, stalled, HITL)
            if link.connected and (link.hitl or not link.in_lockstep):
                ready, _, _ = select.select([link], [], [], 0)
                if ready or link.gateway is not None:
                    link.read()
        return time.monotonic() - start

    def close(self) -> None:
        for link in self.links:
            link.close()
