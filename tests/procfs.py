"""Processes as /proc shows them: for tests that check who owns and who outlives whom."""

from __future__ import annotations

from pathlib import Path


def _stat(pid: int) -> list[str]:
    """The fields of /proc/PID/stat after the command name: state, ppid, …"""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def alive(pid: int) -> bool:
    """Running (a zombie nobody has reaped yet has exited)."""
    try:
        return _stat(pid)[0] != "Z"
    except FileNotFoundError:
        return False


def parent(pid: int) -> int:
    return int(_stat(pid)[1])


def descendants(pid: int) -> dict[int, str]:
    """Live descendants of `pid`: {pid: command line}."""
    parents, cmdlines = {}, {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        child = int(stat.parent.name)
        try:
            fields = _stat(child)
            cmdlines[child] = (stat.parent / "cmdline").read_bytes()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if fields[0] != "Z":
            parents[child] = int(fields[1])
    found, frontier = {}, [pid]
    while frontier:
        ancestor = frontier.pop()
        for child, ppid in parents.items():
            if ppid == ancestor and child not in found:
                found[child] = cmdlines[child].replace(b"\0", b" ").decode(errors="replace")
                frontier.append(child)
    return found
