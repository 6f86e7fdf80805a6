"""The mock as a child process: it never outlives the process that started it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .procfs import alive

ROOT = Path(__file__).resolve().parents[1]
OWNER = """
from groundstation.mock.process import MockProcess
mock = MockProcess(extra_args=["--status-interval", "0"]).start()  # silent: no broken pipe
print(mock.pid, flush=True)
import time
time.sleep(120)
"""


def test_a_mock_whose_owner_is_killed_stops_by_itself():
    owner = subprocess.Popen(
        [sys.executable, "-c", OWNER], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    mock_pid = None
    try:
        mock_pid = int(owner.stdout.readline())
        assert alive(mock_pid)
        owner.kill()  # SIGKILL: no cleanup in the owner at all
        owner.wait(10)
        deadline = time.monotonic() + 5
        while alive(mock_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(mock_pid), "the orphaned mock is still running"
    finally:
        if owner.poll() is None:
            owner.kill()
        if mock_pid is not None and alive(mock_pid):
            os.kill(mock_pid, signal.SIGKILL)
