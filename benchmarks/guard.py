"""What the link guard costs: one-way latency and CPU per datagram, through the guard and
directly, measured side by side in one run.

A "vehicle" socket and a "MAVSDK" socket exchange 280-byte datagrams at `--rate` per second
(a fleet's telemetry is of that order: attitude, positions, status of five systems): first
straight to each other over loopback, then through a `LinkGuard` holding the vehicle's port,
in both directions. Prints p50 / p99 / max one-way latency (µs), the process CPU per
datagram (µs; the guard's thread included; the sender sleeps between datagrams, as the control loop
mostly does) and the ratios guard / direct.

    .venv/bin/python benchmarks/guard.py [--count 3000] [--rate 1500]
"""

from __future__ import annotations

import argparse
import socket
import struct
import time

import numpy as np

from groundstation.fleet.guard import LinkGuard

PAYLOAD_BYTES = 280
STAMP = struct.Struct("<d")


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def _exchange(send: socket.socket, to, recv: socket.socket, count: int, rate_hz: float):
    """One-way latencies (s) of `count` datagrams, and the process CPU (s) they took."""
    period_s = 1.0 / rate_hz
    filler = bytes(PAYLOAD_BYTES - STAMP.size)
    latencies = np.empty(count)
    cpu0, t0 = time.process_time(), time.perf_counter()
    for k in range(count):
        if (wait_s := t0 + k * period_s - time.perf_counter()) > 0:
            time.sleep(wait_s)  # idle between datagrams, as the control loop mostly is
        send.sendto(STAMP.pack(time.perf_counter()) + filler, to)
        data = recv.recv(2048)
        latencies[k] = time.perf_counter() - STAMP.unpack_from(data)[0]
    return latencies, time.process_time() - cpu0


def _row(name: str, lat: np.ndarray, cpu_s: float, count: int) -> tuple[float, float]:
    p50, p99, top = (np.percentile(lat, q) * 1e6 for q in (50, 99, 100))
    cpu_us = cpu_s / count * 1e6
    print(f"{name:<28} {p50:8.1f} {p99:8.1f} {top:9.1f} {cpu_us:10.1f}")
    return p50, cpu_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=3000, help="datagrams per case")
    parser.add_argument("--rate", type=float, default=1500.0, help="datagrams per second")
    args = parser.parse_args()
    vehicle, mavsdk = _socket(), _socket()
    probe = _socket()
    port = probe.getsockname()[1]
    probe.close()
    guard = LinkGuard.claim([("vehicle1", f"udpin://127.0.0.1:{port}", True)])
    try:
        guard.pin("vehicle1", vehicle.getsockname())
        inner = ("127.0.0.1", int(guard.mavsdk_url("vehicle1").rsplit(":", 1)[1]))
        mavsdk.sendto(b"hello", inner)  # the guard learns MAVSDK's socket from its first
        vehicle.recv(2048)  # and passes it on to the vehicle
        n, rate = args.count, args.rate
        print(f"{n} datagrams of {PAYLOAD_BYTES} B at {rate:g}/s, one-way latency (µs)")
        print(f"{'case':<28} {'p50':>8} {'p99':>8} {'max':>9} {'CPU µs/dg':>10}")
        direct_in = _row(
            "direct, vehicle → MAVSDK",
            *_exchange(vehicle, mavsdk.getsockname(), mavsdk, n, rate),
            n,
        )
        guard_in = _row(
            "guard, vehicle → MAVSDK", *_exchange(vehicle, ("127.0.0.1", port), mavsdk, n, rate), n
        )
        direct_out = _row(
            "direct, MAVSDK → vehicle",
            *_exchange(mavsdk, vehicle.getsockname(), vehicle, n, rate),
            n,
        )
        guard_out = _row("guard, MAVSDK → vehicle", *_exchange(mavsdk, inner, vehicle, n, rate), n)
        for name, (g, d) in (
            ("vehicle → MAVSDK", (guard_in, direct_in)),
            ("MAVSDK → vehicle", (guard_out, direct_out)),
        ):
            print(
                f"guard / direct, {name}: latency p50 ×{g[0] / d[0]:.2f}, "
                f"CPU ×{g[1] / d[1]:.2f} (+{g[1] - d[1]:.1f} µs per datagram)"
            )
        print(f"foreign sources seen: {len(guard.foreign_sources())}")
    finally:
        guard.close()
        vehicle.close()
        mavsdk.close()


if __name__ == "__main__":
    main()
