"""A ground station killed mid-flight (SIGKILL) leaves a log that still reads and reports,
up to about a second before the kill."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from groundstation.flightlog import read_flight
from groundstation.flightlog.synthetic import default_power_w
from groundstation.report.energy import analyse

CHILD = """
import sys
from groundstation.flightlog.synthetic import write_synthetic_flight
write_synthetic_flight(sys.argv[1], duration_s=10.0, paced=True)
"""


def kill_writer_mid_flight(path, run_s: float) -> int:
    """Start a 50 Hz paced writer, SIGKILL it after `run_s`; return the kill's UTC ns."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)])
    try:
        deadline = time.monotonic() + 30
        while not (path.exists() and path.stat().st_size > 0):
            assert proc.poll() is None and time.monotonic() < deadline, "writer did not start"
            time.sleep(0.01)
        time.sleep(run_s)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    return kill_ns


@pytest.mark.wall_s(6)
@pytest.mark.timeout(120)
def test_killed_writer_loses_at_most_about_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    kill_ns = kill_writer_mid_flight(path, run_s=5.3)  # FOLLOW_TRAJ from 3 s to 8 s
    log = read_flight(path)
    assert not log.complete
    assert log.end_utc_ns is not None and log.start_utc_ns is not None
    loss_s = (kill_ns - log.end_utc_ns) / 1e9
    assert 0.0 <= loss_s <= 1.0, loss_s
    assert log.metadata is not None and log.metadata.mission == "synthetic"

    report = analyse(log)  # the FOLLOW_TRAJ segment runs to the end of what the file holds
    follow = next(e.utc_ns for e in log.transitions if e.fields["to_state"] == "FOLLOW_TRAJ")
    last_battery = min(int(b.utc_ns[-1]) for b in log.batteries.values())
    assert report.figures.duration_s == pytest.approx((last_battery - follow) / 1e9, abs=0.03)
    # Independent figure: the synthetic power model on a fine grid over the same span.
    t_s = (np.linspace(follow, last_battery, 5001) - log.start_utc_ns) / 1e9
    total = sum(np.array([default_power_w(k, t) for t in t_s]) for k in range(4))
    assert report.figures.avg_total_power_w == pytest.approx(total.mean(), rel=1e-3)
