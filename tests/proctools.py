"""Helpers for end-to-end tests: find Tether processes, wait on conditions with deadlines."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path


def tether_processes() -> dict[int, str]:
    """pid -> command line of every running `python -m tether_cli.main` process."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if "tether_cli.main" in cmd and ") Z " not in stat:  # zombies are gone already
            out[int(entry.name)] = cmd
    return out


def leftovers(tmp: Path) -> list[int]:
    """Tether processes of this test only: their command lines name its tmp_path (a
    scan of every Tether process would also kill a concurrent test run's)."""
    return sorted(pid for pid, cmd in tether_processes().items() if str(tmp) in cmd)


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` until true; fail naming ``what`` after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.05)


def kill_all(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
