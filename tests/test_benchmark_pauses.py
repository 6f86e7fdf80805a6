"""The arithmetic that separates the machine's pauses from the stream (benchmarks/)."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from machine_pauses import _union, net_gaps, outside_pauses, paused_share


def test_a_pause_is_when_any_cpu_stalled():
    cpu0 = [(1.0, 1.05), (2.0, 2.01), (3.0, 3.10)]
    cpu1 = [(1.02, 1.08), (2.5, 2.6), (3.05, 3.06), (3.08, 3.2)]
    assert _union(cpu0 + cpu1) == [(1.0, 1.08), (2.0, 2.01), (2.5, 2.6), (3.0, 3.2)]
    assert _union([]) == []


def test_each_gap_loses_the_paused_time_inside_it_and_nothing_else():
    arrivals = np.array([0.00, 0.02, 0.04, 0.10, 0.12, 0.145, 0.16])
    pauses = [(0.05, 0.09), (0.135, 0.14)]  # 40 ms inside the 60 ms gap; 5 ms in a 25 ms one
    net = net_gaps(arrivals, pauses)
    assert np.allclose(net, [0.02, 0.02, 0.02, 0.02, 0.02, 0.015])
    assert np.allclose(net_gaps(arrivals, []), np.diff(arrivals))
    assert np.allclose(net_gaps(arrivals, [(0.0, 0.3)]), 0.0)  # a pause over everything
    assert np.isclose(paused_share(pauses, 0.0, 0.5), 0.09)


def test_the_cross_check_drops_the_gaps_a_pause_touched():
    arrivals = np.array([0.00, 0.02, 0.04, 0.10, 0.12, 0.14, 0.16])
    kept = outside_pauses(arrivals, [(0.045, 0.095)], margin_s=0.005)
    assert np.allclose(kept, [0.02, 0.02, 0.02, 0.02, 0.02])
    # the gap starting within the margin after a pause starts from a wake-up: dropped too
    assert len(outside_pauses(arrivals, [(0.119, 0.1195)], margin_s=0.005)) == 4
