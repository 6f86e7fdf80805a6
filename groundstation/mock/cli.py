"""`groundstation mock`: N PX4-like vehicles (four by default) and the payload until Ctrl-C,
SIGTERM, the control channel's `stop`, or (`--exit-with-parent`) the death of the process that
started it.

Prints one JSON line `{"mock": "ready", ...}` (ports, system IDs, control port) first, then
one status line per second. With `--virtual-payload URL…` it instead simulates only the
payload on cables hung from the real autopilots at those MAVLink URLs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from pathlib import Path

from groundstation import px4
from groundstation.flagtypes import integer_in, integers_in, number_in
from groundstation.fleet.holders import udp_port_holders
from groundstation.fleet.signing import SigningError, load_key
from groundstation.mock.faults import parse_fault
from groundstation.mock.payload_link import PAYLOAD_SYSID
from groundstation.model import MAX_CABLES, MIN_CABLES, PayloadParams

MAX_VEHICLES = MAX_CABLES
PORT = integer_in(1, 65535)
# A stated range around the 500 Hz default, chosen, not a measured stability limit.
MIN_PHYSICS_RATE_HZ = 200.0
MAX_PHYSICS_RATE_HZ = 5000.0
MAX_MODEL_CHARS = 65536


def payload_model(text: str) -> PayloadParams:
    """`--payload-model`: payload parameters as JSON (a plan file's model.params, or a fleet
    file's [payload.model] overrides of the paper's), range-checked as any model is."""
    if len(text) > MAX_MODEL_CHARS:
        raise argparse.ArgumentTypeError(f"{len(text)} characters; allowed ≤ {MAX_MODEL_CHARS}")
    try:
        return PayloadParams().with_overrides(json.loads(text), "payload model")
    except ValueError as exc:  # json.JSONDecodeError is one
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--vehicles", type=integer_in(1, MAX_VEHICLES), default=4, help="number of vehicles (4)"
    )
    parser.add_argument(
        "--base-port",
        type=PORT,
        default=px4.SITL_API_SEND_PORT,
        help="PX4 SITL ports: vehicle i sends B+i, listens B+40+i (14540)",
    )
    parser.add_argument(
        "--send-ports", type=integers_in(1, 65535, MAX_VEHICLES), help="send ports, comma list"
    )
    parser.add_argument(
        "--listen-ports", type=integers_in(1, 65535, MAX_VEHICLES), help="listen ports"
    )
    parser.add_argument("--payload-port", type=PORT, help="payload send port (B+N)")
    parser.add_argument("--payload-listen-port", type=PORT, help="payload listen port (B+40+N)")
    parser.add_argument(
        "--sysids", type=integers_in(1, 255, MAX_VEHICLES), help="system IDs, comma list (1..N)"
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:key=value,…",
        help="fault to inject (repeatable), see groundstation.mock.faults",
    )
    parser.add_argument(
        "--payload-model",
        type=payload_model,
        metavar="JSON",
        help="the payload's parameters as JSON, e.g. a fleet file's payload.model "
        "(default: the paper's four-cable payload); its cable count must be --vehicles",
    )
    parser.add_argument(
        "--no-payload",
        action="store_true",
        help="the vehicles alone: no payload, no cables (whatever their count)",
    )
    parser.add_argument(
        "--virtual-payload",
        nargs="+",
        metavar="URL",
        help="simulate the payload on these real autopilots' MAVLink URLs",
    )
    parser.add_argument(
        "--local-origins",
        choices=("own", "shared"),
        default="own",
        help="each vehicle's local NED frame starts where it stands, as on PX4 (own, the "
        "default), or all share the world frame, as with motion capture (shared)",
    )
    parser.add_argument(
        "--vehicle-vision",
        action="store_true",
        help="with --virtual-payload: also send each vehicle its true pose in the payload's "
        "frame (VISION_POSITION_ESTIMATE), as motion capture would",
    )
    parser.add_argument(
        "--physics-rate",
        type=number_in(MIN_PHYSICS_RATE_HZ, MAX_PHYSICS_RATE_HZ, "Hz"),
        default=500.0,
        help="Hz (500)",
    )
    parser.add_argument(
        "--odometry-rate", type=number_in(1.0, 1000.0, "Hz"), default=100.0, help="Hz (100)"
    )
    parser.add_argument(
        "--control-port",
        type=integer_in(0, 65535),
        default=0,
        help="TCP port of the JSON control channel (0 = ephemeral)",
    )
    parser.add_argument(
        "--status-interval",
        type=number_in(-1e6, 1e6, "s"),
        default=1.0,
        help="seconds between status lines (≤ 0: none)",
    )
    parser.add_argument(
        "--clock-file",
        type=Path,
        default=None,
        help="publish the simulated time in this file, for a ground station to fly by",
    )
    parser.add_argument(
        "--signing-key",
        action="append",
        default=[],
        type=signing_key_flag,
        metavar="SYSID=PATH",
        help="the vehicle of system ID SYSID was provisioned with the key in PATH (signing "
        "required on its link, as PX4 with a key); repeat per vehicle",
    )
    parser.add_argument(
        "--dynamics",
        choices=("ideal", "px4"),
        default="ideal",
        help="the vehicles' dynamics: ideal (the thrust follows the position controller "
        "through the rotors' lag alone) or px4 (PX4's attitude loop and estimator delay, as "
        "measured on PX4; default ideal)",
    )
    parser.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started this one dies (MockProcess sets it)",
    )


def signing_key_flag(text: str) -> tuple[int, bytes]:
    """`SYSID=PATH` → (system ID, the key in PATH); argparse names the flag on error."""
    sysid, sep, path = text.partition("=")
    if not sep or not sysid.isdigit() or not 1 <= int(sysid) <= 255 or not path:
        raise argparse.ArgumentTypeError(
            f"{text!r}: allowed SYSID=PATH, SYSID a system ID in 1–255"
        )
    try:
        return int(sysid), load_key(Path(path))
    except SigningError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def check_arguments(args: argparse.Namespace) -> None:
    """What one flag's type cannot see: the flags against each other. Raises ValueError."""
    n = len(args.virtual_payload) if args.virtual_payload else args.vehicles
    if args.virtual_payload and not MIN_CABLES <= n <= MAX_CABLES:
        raise ValueError(f"--virtual-payload: {n} URLs; allowed {MIN_CABLES} to {MAX_CABLES}")
    if args.base_port + 40 + n > 65535:
        raise ValueError(
            f"--base-port {args.base_port}: with {n} vehicles allowed at most {65535 - 40 - n}"
        )
    for flag in ("send_ports", "listen_ports", "sysids"):
        values = getattr(args, flag)
        if values is not None and len(values) != n:
            raise ValueError(f"--{flag.replace('_', '-')}: {len(values)} values for {n} vehicles")
    if args.no_payload and (args.payload_model is not None or args.virtual_payload):
        other = "--payload-model" if args.payload_model is not None else "--virtual-payload"
        raise ValueError(f"--no-payload: not allowed with {other}")
    model = args.payload_model
    if model is not None and model.n_cables != n:
        given = f"{n} --virtual-payload URLs" if args.virtual_payload else f"--vehicles {n}"
        raise ValueError(
            f"--payload-model: {model.n_cables} cables for {given}; allowed a payload "
            f"with one cable per vehicle ({n})"
        )
    sysids = [*(args.sysids or range(1, n + 1)), PAYLOAD_SYSID]
    for sysid, _ in args.signing_key:
        if sysid not in sysids:
            raise ValueError(
                f"--signing-key {sysid}=…: no vehicle has system ID {sysid}; allowed {sysids}"
            )
    if args.odometry_rate > args.physics_rate:
        raise ValueError(
            f"--odometry-rate {args.odometry_rate:g}: allowed at most --physics-rate "
            f"({args.physics_rate:g} Hz)"
        )


def held_ports_refusal(listen_ports: list[int], send_ports: list[int]) -> str:
    """Why the mock must not start ("" if it may): a port it would listen on is taken, or a
    port it would send to is held by another process. That is a ground station's: a second
    mock there would be a second source of its vehicles, in the middle of a flight."""
    for port in send_ports:
        if holders := udp_port_holders(port):
            who = ", ".join(h.describe() for h in holders)
            return (
                f"UDP port {port}, where a vehicle would send, is held by {who}: a ground "
                "station is using these vehicles' links; refusing to start a second source"
            )
    for port in listen_ports:
        if holders := udp_port_holders(port):
            who = ", ".join(h.describe() for h in holders)
            return f"UDP port {port} (a vehicle's listen port) is held by {who}"
    return ""


def run(args: argparse.Namespace) -> int:
    args.parent_pid = os.getppid() if args.exit_with_parent else None  # before any setup
    try:
        check_arguments(args)
        faults = tuple(parse_fault(f) for f in args.fault)
    except ValueError as exc:
        print(f"groundstation mock: {exc}", file=sys.stderr)
        return 2
    if args.virtual_payload:
        from groundstation.mock.virtual_payload import run_virtual_payload

        return run_virtual_payload(args)
    from groundstation.mock.control import ControlServer, serve_until_stopped
    from groundstation.mock.fleet import MockConfig, MockFleet, MockPorts
    from groundstation.mock.physics import VEHICLE_DYNAMICS

    n = args.vehicles
    sitl = MockPorts.px4_sitl(n, args.base_port)
    ports = MockPorts(
        args.send_ports or sitl.send_ports,
        args.listen_ports or sitl.listen_ports,
        args.payload_port or sitl.payload_send_port,
        args.payload_listen_port or sitl.payload_listen_port,
    )
    if why := held_ports_refusal(
        [*ports.listen_ports, ports.payload_listen_port],
        [*ports.send_ports, ports.payload_send_port],
    ):
        print(f"groundstation mock: {why}", file=sys.stderr)
        return 1
    try:
        fleet = MockFleet(
            MockConfig(
                ports,
                sysids=args.sysids or (),
                payload=None if args.no_payload else args.payload_model or PayloadParams(),
                faults=faults,
                physics_rate_hz=args.physics_rate,
                odometry_rate_hz=args.odometry_rate,
                own_origins=args.local_origins == "own",
                clock_path=args.clock_file,
                signing_keys=dict(args.signing_key),
                vehicle=VEHICLE_DYNAMICS[args.dynamics],
            )
        )
    except (OSError, ValueError) as exc:
        print(f"groundstation mock: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    server = ControlServer(fleet, stop.set, port=args.control_port).start()
    fleet.start()
    print(
        json.dumps(
            {
                "mock": "ready",
                "control_port": server.port,
                "sysids": fleet.sysids,
                "send_ports": ports.send_ports,
                "listen_ports": ports.listen_ports,
                "payload_port": ports.payload_send_port,
                "local_origins": args.local_origins,
            }
        ),
        flush=True,
    )
    try:
        serve_until_stopped(stop, args.status_interval, fleet.status_line, args.parent_pid)
    finally:
        fleet.stop()
        server.close()
    return 0
