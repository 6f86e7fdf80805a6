"""How the simulator reaches one PX4: a byte stream it can wait on with select().

- :class:`TcpServer`: PX4 SITL's `simulator_mavlink` is a TCP client of port 4560 + i; the
  server accepts it whenever it comes (again after a PX4 restart). PX4 SITL runs in lockstep:
  its clock is the simulator's.
- :class:`SerialPort`: PX4 on a flight controller in HITL mode (`SYS_HITL` 1), on its USB CDC
  port or a UART: the device opened raw (termios: 8N1, no flow control, no echo) at its baud
  rate, and reopened when it disappears and comes back (a USB replug). PX4 on hardware runs on
  its own clock, so this link is free-running, never in lockstep.

termios on `os.open` rather than pyserial: the link must be a file descriptor for the
lockstep's select() beside the TCP sockets, and the simulator runs on Linux only (as PX4 SITL).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import termios
import time

from groundstation.fleet.holders import device_holders

DEFAULT_BAUD = 921600  # PX4's HITL docs (jMAVSim -b 921600); a USB CDC port ignores it
_COMMON_BAUDS = (
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    460800,
    500000,
    576000,
    921600,
    1000000,
    1152000,
    1500000,
    2000000,
    3000000,
    4000000,
)
BAUD_RATES = tuple(b for b in _COMMON_BAUDS if hasattr(termios, f"B{b}"))  # termios can set
REOPEN_INTERVAL_S = 0.5  # a missing serial device is looked for again this often
OUT_BUFFER_MAX_BYTES = 65536  # a port that takes nothing for this long drops what waits


class TransportError(Exception):
    """A link that cannot be opened; the message names the device or port and the cause."""


class TcpServer:
    """The server PX4 SITL instance i connects to (`host`:`port`, port 4560 + i)."""

    lockstep = True

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.port = port
        self.name = f"TCP {host}:{port}"
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, port))
        except OSError as exc:
            self._server.close()
            raise TransportError(f"{self.name}: {exc.strerror}") from None
        self._server.listen(1)
        self._server.setblocking(False)
        self._sock: socket.socket | None = None
        self.problem = ""  # why it is not connected, "" when nothing is wrong
        self.opens = 0  # connections accepted: one more after each PX4 restart

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> bool:
        """Take a pending connection from PX4 (replacing a closed one); whether connected."""
        with contextlib.suppress(BlockingIOError):
            sock, _ = self._server.accept()
            self.drop()
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            self._sock = sock
            self.opens += 1
        return self._sock is not None

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else -1

    def write(self, data: bytes) -> bool:
        """Send all of `data`; False (and the connection dropped) when PX4 has gone."""
        if self._sock is None:
            return False
        try:
            self._sock.sendall(data)
        except (BlockingIOError, BrokenPipeError, ConnectionResetError):
            self.drop()
            return False
        return True

    def read(self) -> bytes | None:
        """What PX4 sent (b"" if nothing yet); None (and dropped) when it has gone."""
        if self._sock is None:
            return None
        try:
            data = self._sock.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self.drop()
            return None
        return data

    def drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def close(self) -> None:
        self.drop()
        self._server.close()


def check_baud(baud: int) -> int:
    """`baud` if termios can set it, else ValueError naming the allowed rates."""
    if baud not in BAUD_RATES:
        raise ValueError(f"baud {baud}: allowed {', '.join(map(str, BAUD_RATES))}")
    return baud


def _configure_raw(fd: int, baud: int) -> None:
    """8 data bits, no parity, one stop bit, no flow control, no line discipline, `baud`."""
    iflag, oflag, cflag, lflag, _, _, cc = termios.tcgetattr(fd)
    t = termios
    iflag &= ~(
        t.IGNBRK
        | t.BRKINT
        | t.PARMRK
        | t.ISTRIP
        | t.INLCR
        | t.IGNCR
        | t.ICRNL
        | t.IXON
        | t.IXOFF
        | t.IXANY
    )
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | termios.CRTSCTS)
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    # VMIN 1: a non-blocking read of nothing is EAGAIN, so 0 bytes means hung up (VMIN 0
    # would read 0 bytes whenever nothing has come)
    cc[termios.VMIN], cc[termios.VTIME] = 1, 0
    speed = getattr(termios, f"B{baud}")
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])
    termios.tcflush(fd, termios.TCIOFLUSH)  # what waited from before is stale


def open_serial(device: str, baud: int) -> int:
    """The device opened raw and non-blocking (its fd), or TransportError saying why not."""
    holders = device_holders(device) if os.path.exists(device) else []
    if holders:
        who = ", ".join(h.describe() for h in holders)
        raise TransportError(
            f"{device}: held by {who} (QGroundControl holds a flight controller's USB port "
            "while it runs: close it)"
        )
    try:
        fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise TransportError(
            f"{device}: no such device (is the flight controller plugged in and booted? "
            "`ls /dev/serial/by-id/` lists the serial ports)"
        ) from None
    except PermissionError:
        raise TransportError(
            f"{device}: permission denied (add this user to the 'dialout' group and log in again)"
        ) from None
    except OSError as exc:
        why = "busy: another program holds it" if exc.errno == errno.EBUSY else exc.strerror
        raise TransportError(f"{device}: {why}") from None
    try:
        if not os.isatty(fd):
            raise TransportError(f"{device}: not a serial port")
        _configure_raw(fd, baud)
        with contextlib.suppress(OSError):  # no other opener while the simulator has it
            fcntl.ioctl(fd, termios.TIOCEXCL)
    except TransportError:
        os.close(fd)
        raise
    except OSError as exc:
        os.close(fd)
        raise TransportError(f"{device}: cannot configure it: {exc.strerror}") from None
    return fd


class SerialPort:
    """A flight controller's serial port (`device` at `baud`), reopened after it goes away.

    The first open happens here and raises :class:`TransportError` (the device missing, not a
    serial port, held by another program, not permitted). Later, a device that went away is
    looked for again every :data:`REOPEN_INTERVAL_S` by :meth:`connect`, its cause in
    `problem`."""

    lockstep = False

    def __init__(self, device: str, baud: int = DEFAULT_BAUD) -> None:
        self.device = device
        self.baud = check_baud(baud)
        self.name = f"{device} at {baud} baud"
        self.port = None
        self._fd: int | None = open_serial(device, baud)
        self._out = b""
        self._reopen_at = 0.0
        self.problem = ""
        self.opens = 1  # times the device was opened: > 1 after a replug
        self.dropped_bytes = 0  # written while the port took nothing

    @property
    def connected(self) -> bool:
        return self._fd is not None

    def connect(self) -> bool:
        """Open the device again if it went away and is back; whether it is open."""
        if self._fd is None and time.monotonic() >= self._reopen_at:
            try:
                self._fd = open_serial(self.device, self.baud)
            except TransportError as exc:
                self.problem = str(exc)
                self._reopen_at = time.monotonic() + REOPEN_INTERVAL_S
            else:
                self.problem = ""
                self.opens += 1
        return self._fd is not None

    def fileno(self) -> int:
        return self._fd if self._fd is not None else -1

    def write(self, data: bytes) -> bool:
        """Queue `data` and write what the port takes now; False (and dropped) when the device
        has gone. A port that takes nothing for :data:`OUT_BUFFER_MAX_BYTES` loses the queue."""
        if self._fd is None:
            return False
        self._out += data
        try:
            n = os.write(self._fd, self._out)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._lost(exc.strerror or "write failed")
            return False
        self._out = self._out[n:]
        if len(self._out) > OUT_BUFFER_MAX_BYTES:
            self.dropped_bytes += len(self._out)
            self._out = b""
        return True

    def read(self) -> bytes | None:
        """What PX4 sent (b"" if nothing yet); None (and dropped) when the device has gone."""
        if self._fd is None:
            return None
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO: unplugged (or the pty's other end closed)
            self._lost(exc.strerror or "read failed")
            return None
        if not data:  # hang-up
            self._lost("hung up")
            return None
        return data

    def _lost(self, why: str) -> None:
        self.drop()
        self.problem = f"{self.device}: {why}; reopening"

    def drop(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
        self._fd = None
        self._out = b""
        self._reopen_at = time.monotonic() + REOPEN_INTERVAL_S

    def close(self) -> None:
        self.drop()
