"""A flight's links are its own (mock): every command that would open a flying fleet's ports
refuses before it opens anything, naming the flight; a second source claiming a vehicle is
refused before the flight and raised in it, and never changes what the runner sees."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.fleet.config import dump_fleet, load_fleet
from groundstation.fleet.guard import LinkGuard, PortHeldError, heartbeat_senders, udpin_address
from groundstation.fleet.holders import udp_port_holders
from groundstation.flightlog import read_flight
from groundstation.fly.target import fleet_on_mock
from groundstation.mock.process import MockProcess

from .links_held import (
    PLAN,
    ROOT,
    Spoofer,
    WatchedFlight,
    all_at_once,
    groundstation,
    hover_script,
    summary_figures,
)
from .simtime_support import TRACKING_BOUNDS_M

FLEET = ROOT / "missions" / "fleet.toml"


def _fleet_file(tmp_path: Path, mock: MockProcess) -> Path:
    """The fleet file of a running mock, as a team writes one for `groundstation mock`."""
    config = fleet_on_mock(load_fleet(FLEET), mock.ports.urls(), mock.ready["local_origins"])
    path = tmp_path / "fleet.toml"
    path.write_text(dump_fleet(config, tmp_path))
    return path


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def test_a_held_port_is_refused_naming_its_holder_and_nothing_stays_bound():
    first = LinkGuard.claim([("vehicle1", "udpin://127.0.0.1:0", True)])
    try:
        port = first._slots["vehicle1"].outer.getsockname()[1]
        # another socket, even one asking for address reuse as MAVSDK's do, is refused
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            with pytest.raises(OSError):
                s.bind(("127.0.0.1", port))
        free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        free.bind(("127.0.0.1", 0))
        free_port = free.getsockname()[1]
        free.close()
        slots = [
            ("vehicle1", f"udpin://127.0.0.1:{free_port}", True),
            ("vehicle2", f"udpin://0.0.0.0:{port}", True),
        ]
        with pytest.raises(PortHeldError, match=rf"vehicle2 .*UDP port {port} is held by"):
            LinkGuard.claim(slots)
        # the first slot, bound before the refusal, was released again
        LinkGuard.claim(slots[:1]).close()
    finally:
        first.close()
    LinkGuard.claim([("vehicle1", f"udpin://127.0.0.1:{port}", True)]).close()


def test_the_listening_urls_are_the_guarded_ones():
    assert udpin_address("udpin://0.0.0.0:14540") == ("0.0.0.0", 14540)
    assert udpin_address("udpin://:14541") == ("0.0.0.0", 14541)
    assert udpin_address("udp://:14542") == ("0.0.0.0", 14542)  # MAVSDK listens there too
    for url in (
        "udpout://127.0.0.1:14540",
        "udp://10.0.0.2:14540",
        "tcpin://0.0.0.0:5760",
        "serial:///dev/ttyACM0:57600",
    ):
        assert udpin_address(url) is None, url


@given(st.binary(max_size=600))
def test_any_datagram_names_its_heartbeat_senders_without_raising(data):
    assert heartbeat_senders(data, autopilots_only=True) <= set(range(256))


@given(
    st.lists(st.tuples(st.integers(0, 65535), st.integers(0, 2**32 - 1)), max_size=20),
    st.integers(1, 65535),
)
def test_udp_tables_are_read_for_the_port_asked(tmp_path_factory, rows, port):
    """/proc/net/udp as Linux writes it; nothing in it is owned by a visible process here."""
    proc = tmp_path_factory.mktemp("proc")
    (proc / "net").mkdir()
    header = (
        "sl local_address rem_address st tx_queue rx_queue tr tm->when retrnsmt uid timeout inode\n"
    )
    body = "".join(
        f"{k}: 0100007F:{p:04X} 00000000:0000 07 00000000:00000000 00:00000000 00000000 0 0 "
        f"{inode} 2 0000000000000000 0\n"
        for k, (p, inode) in enumerate(rows)
    )
    (proc / "net" / "udp").write_text(header + body)
    holders = udp_port_holders(port, proc)
    bound = any(p == port for p, _ in rows)
    assert (holders != []) == bound
    assert all(h.pid is None for h in holders)


@pytest.mark.timeout(120)
def test_a_forged_vehicle_before_the_flight_is_refused(tmp_path):
    with MockProcess() as mock:
        fleet = _fleet_file(tmp_path, mock)
        port = _port(mock.ports.urls()[0])
        with Spoofer(port) as spoofer:
            out = groundstation(
                "fly",
                "--headless",
                "--fleet",
                str(fleet),
                "--plan",
                str(PLAN),
                "--log-dir",
                str(tmp_path / "logs"),
            )
        truth = mock.truth()
    assert out.returncode == 1, out.stdout + out.stderr
    host, sport = spoofer.address
    assert "vehicle1" in out.stderr and "system 1 heard from 2 sources" in out.stderr
    assert f"{host}:{sport}" in out.stderr and "nothing armed" in out.stderr
    assert not any(v["armed"] for v in truth["vehicles"])
    assert not (tmp_path / "logs").exists()  # no log of a flight that never connected


@pytest.mark.alone  # seven commands start beside the flight: no other flight beside them
@pytest.mark.timeout(600)
def test_a_flight_keeps_its_links_against_every_command_and_a_forged_vehicle(tmp_path):
    """The issue's day: a flight on a fleet file; once FOLLOW_TRAJ has begun, every command
    that opens a fleet port is run beside it and refused naming the flight, while a forged
    vehicle 1 sends 'disarmed, AUTO.LAND' until the flight is over."""
    with MockProcess() as mock:
        fleet = _fleet_file(tmp_path, mock)
        assert groundstation("params", "apply", str(fleet)).returncode == 0
        script = tmp_path / "script.txt"
        release = tmp_path / "release"
        script.write_text(hover_script(release))
        flight = WatchedFlight(
            [
                "--fleet",
                str(fleet),
                "--plan",
                str(PLAN),
                "--script",
                str(script),
                "--log-dir",
                str(tmp_path / "logs"),
            ]
        )
        try:
            assert flight.wait_for("HOVER → FOLLOW_TRAJ", 120), flight.output
            python = Path(sys.executable).name
            holder = (
                f"PID {flight.proc.pid} ({python} -m groundstation fly --headless --fleet {fleet}"
            )
            p = mock.ports
            second = tmp_path / "second"
            commands = {
                "params check": ["params", "check", str(fleet)],
                "params diff": ["params", "diff", str(fleet)],
                "params apply": ["params", "apply", str(fleet)],
                "a second fly": [
                    "fly",
                    "--headless",
                    "--fleet",
                    str(fleet),
                    "--plan",
                    str(PLAN),
                    "--log-dir",
                    str(second),
                ],
                "the TUI": [
                    "fly",
                    "--fleet",
                    str(fleet),
                    "--plan",
                    str(PLAN),
                    "--log-dir",
                    str(second),
                ],
                "mock": [
                    "mock",
                    "--send-ports",
                    ",".join(map(str, p.send_ports)),
                    "--listen-ports",
                    ",".join(map(str, p.listen_ports)),
                    "--payload-port",
                    str(p.payload_send_port),
                    "--payload-listen-port",
                    str(p.payload_listen_port),
                ],
                "sitl": ["sitl", "--fleet", str(fleet), "--px4", str(tmp_path / "no-px4")],
            }
            # all at once, as two engineers at one laptop might, and a forged vehicle 1 from
            # now until the flight is over; niced: on two cores their start-up (1-3 s of CPU
            # each) would slow the mock's physics, which on a flight line runs on the vehicles.
            # The flight hovers after the plan until the test releases it, however long a
            # loaded machine makes the niced commands take.
            with Spoofer(_port(p.urls()[0])) as spoofer:
                t0 = time.monotonic()
                refused = all_at_once(commands, timeout_s=240, nice=19)
                print(f"\n{len(refused)} commands refused in {time.monotonic() - t0:.1f} s")
                assert flight.proc.poll() is None, "refused only once the flight was over"
                assert "LANDING" not in flight.output, "refused only once the flight was landing"
                for name, out in refused.items():
                    assert out.returncode == 1, (name, out.stdout, out.stderr)
                    assert holder in out.stderr and "is held by" in out.stderr, (name, out.stderr)
                assert not second.exists()  # refused before any log was opened
                assert flight.wait_for("FOREIGN_SOURCE", 10), flight.output
                release.touch()
                code = flight.finish(180)
            truth = mock.truth()
        finally:
            if flight.proc.poll() is None:
                flight.proc.kill()
    out = flight.output
    assert code == 0, out
    assert "flight: OK — landed" in out and "LINK_LOST" not in out and "→ SAFETY" not in out
    host, sport = spoofer.address
    alarm = next(line for line in out.splitlines() if "FOREIGN_SOURCE" in line)
    assert (
        f"vehicle1 (udpin://127.0.0.1:{p.send_ports[0]}): a second source {host}:{sport}"
        " sends as system 1" in alarm
    )
    assert f"the slot's pinned source: 127.0.0.1:{p.listen_ports[0]}" in alarm, alarm
    peak_m, rms_m = summary_figures(out)
    print(f"\nFOLLOW_TRAJ beside every refused command: max {peak_m:.3f} m, rms {rms_m:.3f} m")
    # the bounds the undisturbed flights of this suite are held to (test_fly_mock), the peak
    # with 0.1 m more: seven command start-ups on two cores took it to 0.422 m in a clean
    # CI-equivalent run (rms 0.128 m), with the links kept
    max_bound_m, rms_bound_m = TRACKING_BOUNDS_M["ldp"]
    assert peak_m <= max_bound_m + 0.1 and rms_m <= rms_bound_m
    assert all(not v["armed"] for v in truth["vehicles"])

    # What the runner saw of vehicle 1 is vehicle 1's own: armed once, disarmed once, never
    # in LAND, and the flight was LANDED only once it no longer reported itself armed.
    log = read_flight(next((tmp_path / "logs").glob("*.mcap")))
    v1 = log.vehicles[0]
    flips = np.flatnonzero(np.diff(v1.armed.astype(int)))
    assert len(flips) == 2 and v1.armed[flips[0] + 1], flips
    assert "LAND" not in v1.flight_mode and "RETURN_TO_LAUNCH" not in v1.flight_mode
    landed = next(e for e in log.transitions if e.fields["to_state"] == "GROUND")
    # its last armed sample comes before LANDED (the disarmed one may be logged a tick after:
    # the landing task reads the fleet between ticks)
    assert v1.utc_ns[flips[1]] < landed.utc_ns
    alarms = [e for e in log.alarms if "FOREIGN_SOURCE" in json.dumps(e.fields)]
    assert alarms, [e.fields for e in log.alarms]
