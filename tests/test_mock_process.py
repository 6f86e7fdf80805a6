"""The mock as a child process: it never outlives the process that started it, and it stands
in for a fleet with its payload or, when asked, its vehicles alone."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from groundstation.fleet.config import load_fleet
from groundstation.mock.cli import add_arguments, check_arguments
from groundstation.mock.process import MockProcess

from .procfs import alive

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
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


def _fleet(vehicles: int):
    fleet = load_fleet(FLEET)
    return replace(fleet, vehicles=fleet.vehicles[:vehicles])


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("vehicles", "payload"), [(4, True), (4, False), (1, False)])
def test_for_fleet_hangs_the_payload_only_when_asked(vehicles, payload):
    with MockProcess.for_fleet(_fleet(vehicles), payload=payload) as mock:
        truth = mock.truth()
    assert [v["sysid"] for v in truth["vehicles"]] == list(range(1, vehicles + 1))
    assert (truth["payload"] is not None) == payload, truth["payload"]


@pytest.mark.timeout(60)
def test_for_fleet_with_its_payload_refuses_a_vehicle_count_without_a_cable_each():
    with pytest.raises(RuntimeError, match=r"--payload-model: 4 cables for --vehicles 1"):
        MockProcess.for_fleet(_fleet(1)).start()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--no-payload", "--payload-model", "{}"],
            "--no-payload: not allowed with --payload-model",
        ),
        (
            ["--no-payload", "--virtual-payload", *["udpin://127.0.0.1:1"] * 4],
            "--no-payload: not allowed with --virtual-payload",
        ),
    ],
)
def test_no_payload_is_refused_beside_a_payload_model_or_a_virtual_payload(argv, message):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    with pytest.raises(ValueError, match=message):
        check_arguments(parser.parse_args(argv))
