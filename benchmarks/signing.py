"""What signing costs the setpoint stream: one-way latency MAVSDK → vehicle through the link
guard, a signed slot against an unsigned one, side by side in one run.

Two guards hold two ports; a "MAVSDK" socket sends SET_POSITION_TARGET_LOCAL_NED frames at
`--rate` per second, alternately through the unsigned and the signed guard, each to its
"vehicle" socket (which checks nothing: the cost measured is the guard's). Prints p50 / p99 /
max (µs) per case, the process CPU per frame, and signed − unsigned.

    .venv/bin/python benchmarks/signing.py [--count 2000] [--rate 100]
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.guard import LinkGuard
from groundstation.fleet.signing import FrameSigner, SignatureCheck, SigningClock, create_key_file


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def _guard(vehicle: socket.socket, mavsdk: socket.socket, key_dir: Path | None):
    probe = _socket()
    port = probe.getsockname()[1]
    probe.close()
    guard = LinkGuard.claim([("vehicle1", f"udpin://127.0.0.1:{port}", True)])
    if key_dir is not None:
        key = create_key_file(key_dir / "v1.key")
        clock = SigningClock(key_dir / "v1.key")
        guard.sign("vehicle1", FrameSigner(key, 1, clock), SignatureCheck(key))
    guard.pin("vehicle1", vehicle.getsockname())
    inner = ("127.0.0.1", int(guard.mavsdk_url("vehicle1").rsplit(":", 1)[1]))
    return guard, inner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000, help="frames per case")
    parser.add_argument("--rate", type=float, default=100.0, help="frames per second per case")
    args = parser.parse_args()
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    mavsdk = _socket()
    vehicles = [_socket(), _socket()]
    with tempfile.TemporaryDirectory() as key_dir:
        guards = [_guard(vehicles[0], mavsdk, None), _guard(vehicles[1], mavsdk, Path(key_dir))]
        try:
            latencies = np.empty((2, args.count))
            cpu = [0.0, 0.0]
            period_s = 1.0 / (2 * args.rate)
            t0 = time.perf_counter()
            for k in range(2 * args.count):
                case, i = k % 2, k // 2
                if (wait_s := t0 + k * period_s - time.perf_counter()) > 0:
                    time.sleep(wait_s)
                frame = mav.set_position_target_local_ned_encode(
                    i,
                    1,
                    1,
                    mavlink.MAV_FRAME_LOCAL_NED,
                    0b100111111000,
                    1.0,
                    2.0,
                    -3.0,
                    *[0.0] * 8,
                ).pack(mav)
                mav.seq = (mav.seq + 1) % 256
                cpu0, sent = time.process_time(), time.perf_counter()
                mavsdk.sendto(frame, guards[case][1])
                data = vehicles[case].recv(2048)
                latencies[case, i] = time.perf_counter() - sent
                cpu[case] += time.process_time() - cpu0
                assert len(data) == len(frame) + (13 if case else 0)
        finally:
            for guard, _ in guards:
                guard.close()
    print(
        f"{args.count} SET_POSITION_TARGET_LOCAL_NED frames per case at {args.rate:g}/s, "
        "MAVSDK → vehicle through the guard, one-way latency (µs)"
    )
    print(f"{'case':<10} {'p50':>8} {'p99':>8} {'max':>9} {'CPU µs/frame':>13}")
    rows = []
    for name, lat, cpu_s in zip(("unsigned", "signed"), latencies, cpu, strict=True):
        p50, p99, top = (np.percentile(lat, q) * 1e6 for q in (50, 99, 100))
        rows.append((p50, p99, cpu_s / args.count * 1e6))
        print(f"{name:<10} {p50:8.1f} {p99:8.1f} {top:9.1f} {rows[-1][2]:13.1f}")
    (u50, u99, ucpu), (s50, s99, scpu) = rows
    print(
        f"signed − unsigned: p50 +{s50 - u50:.1f} µs, p99 +{s99 - u99:.1f} µs, "
        f"CPU +{scpu - ucpu:.1f} µs per frame (the guard's thread included)"
    )


if __name__ == "__main__":
    main()
