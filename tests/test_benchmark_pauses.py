"""The arithmetic that separates the machine's pauses from the stream (benchmarks/)."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from machine_pauses import _intersect, outside_pauses, paused_share


def test_a_pause_is_when_every_cpu_stalled_at_once():
    cpu0 = [(1.0, 1.05), (2.0, 2.01), (3.0, 3.10)]
    cpu1 = [(1.02, 1.08), (2.5, 2.6), (3.05, 3.06), (3.08, 3.2)]
    assert _intersect(cpu0, cpu1) == [(1.02, 1.05), (3.05, 3.06), (3.08, 3.10)]
    assert _intersect(cpu0, []) == []


def test_gaps_overlapping_a_pause_or_just_after_it_are_dropped():
    arrivals = np.array([0.00, 0.02, 0.04, 0.10, 0.12, 0.14, 0.16])
    pauses = [(0.045, 0.095)]  # the 60 ms gap 0.04 → 0.10 holds it
    kept = outside_pauses(arrivals, pauses, margin_s=0.005)
    assert np.allclose(kept, [0.02, 0.02, 0.02, 0.02, 0.02])
    # the gap starting within the margin after a pause starts from a wake-up stamp
    assert len(outside_pauses(arrivals, [(0.119, 0.1195)], margin_s=0.005)) == 4
    assert np.isclose(paused_share(pauses, 0.0, 0.5), 0.1)
