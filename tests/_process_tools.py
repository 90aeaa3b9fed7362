"""Helpers of the process-lifetime tests: start a script in its own process group, list the
processes of a group, wait until they are gone."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path


def group_pids(pgid: int) -> list[int]:
    """Live (not zombie) processes of the process group ``pgid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(entry.name))
    return out


def alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` that still run (not zombies)."""
    left = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            left.append(pid)
    return left


def wait_gone(pids: list[int], timeout: float = 5.0) -> list[int]:
    """Wait up to ``timeout`` s for ``pids`` to end; return those still alive."""
    deadline = time.monotonic() + timeout
    while (left := alive(pids)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def start_in_group(args: list[str], **kw) -> subprocess.Popen:
    """Start ``args`` in a new session (its own process group), inheriting PYTHONPATH."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.Popen(args, start_new_session=True, env=env, **kw)
