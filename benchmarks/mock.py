"""Mock speed: physics steps/s, real-time factor and CPU share, 4 vehicles + payload.

Two figures, measured side by side in one run:

1. the physics alone, stepped as fast as it goes in this process (RK4, 4 vehicles, 4
   cables, the 6-DoF payload through the model's CasADi function): steps/s, and what that
   means at the mock's 500 Hz (real-time factor, share of one core);
2. the whole mock as the tests run it (`MockProcess`: physics at 500 Hz in real time plus
   the MAVLink telemetry of four vehicles and the payload's ODOMETRY): achieved steps/s,
   simulated/wall time and the child's CPU share from /proc.

Run: `.venv/bin/python benchmarks/mock.py [--seconds 10]`.
"""

from __future__ import annotations

import argparse
import os
import time

from groundstation.mock.physics import MultiliftPhysics, VehicleCommand, hover_formation_ned
from groundstation.mock.process import MockProcess
from groundstation.model import PayloadParams

RATE_HZ = 500.0


def physics_alone(seconds: float) -> float:
    params = PayloadParams()
    physics = MultiliftPhysics(4, params, dt_s=1.0 / RATE_HZ)
    cmds = [VehicleCommand(True, tuple(t)) for t in hover_formation_ned(params, (0, 0, -1.5))]
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(100):
            physics.step(cmds)
        steps += 100
    return steps / (time.perf_counter() - t0)


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def whole_mock(seconds: float) -> tuple[float, float, float]:
    with MockProcess(n_vehicles=4) as mock:
        time.sleep(1.0)  # start-up
        t_a, c_a, truth_a = time.monotonic(), cpu_seconds(mock.pid), mock.truth()
        time.sleep(seconds)
        t_b, c_b, truth_b = time.monotonic(), cpu_seconds(mock.pid), mock.truth()
    wall = t_b - t_a
    steps = truth_b["physics_steps"] - truth_a["physics_steps"]
    sim = truth_b["sim_time_s"] - truth_a["sim_time_s"]
    return steps / wall, sim / wall, (c_b - c_a) / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    rate = physics_alone(args.seconds)
    print(
        f"physics alone:  {rate:8.0f} steps/s  -> real-time factor at {RATE_HZ:.0f} Hz: "
        f"{rate / RATE_HZ:5.2f}x, needs {100 * RATE_HZ / rate:4.1f} % of one core"
    )
    steps, rtf, cpu = whole_mock(args.seconds)
    print(
        f"whole mock:     {steps:8.0f} steps/s  real-time factor {rtf:5.3f}  "
        f"CPU share {100 * cpu:4.1f} % of one core (4 vehicles + payload, MAVLink)"
    )


if __name__ == "__main__":
    main()
