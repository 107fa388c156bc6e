"""Processes from Linux /proc: CPU time, resident memory, children (the fleet tests, bench_speedup, bench_swarm)."""

from __future__ import annotations

import os


def process_stat(pid: int) -> tuple[float, int] | None:
    """(user + system CPU s, resident bytes) of a process, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"), int(fields[21]) * os.sysconf("SC_PAGE_SIZE")


def children(root: int) -> list[int]:
    """The direct children of a process."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rpartition(")")[2].split()[1]) == root:
                        out.append(int(entry))
            except OSError:
                continue
    return out
