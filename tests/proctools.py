"""Helpers for end-to-end tests: find Tether processes, wait on conditions with deadlines,
tell a CI run from a person's."""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

# Every process a test suite starts inherits this marker (conftest.py sets it), so the
# orphan checks see only their own suite's processes, never a concurrent suite's.
SUITE_MARKER = "TETHER_TEST_SUITE"


def in_ci() -> bool:
    """True under CI: the environment variable CI is set to anything but "", "0", "false"
    or "no" (CI services set CI=true; .ci/run sets it when a person runs it by hand).
    Under CI a capability a test needs (network namespaces, chromium) must be there: a
    test fails without it instead of skipping."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def require_module(name: str) -> ModuleType:
    """``name`` imported, for a test module that needs it: where it is missing the module's
    tests are skipped with the reason, except under CI, where every dependency of the suite
    is installed (deploy/install.sh dev) and a missing one fails the collection."""
    try:
        return importlib.import_module(name)
    except ImportError as e:
        reason = f"{name} cannot be imported ({e}); bash deploy/install.sh dev installs it"
        if in_ci():
            pytest.fail(f"CI must have {name}: {reason}", pytrace=False)
        pytest.skip(reason, allow_module_level=True)


def tether_processes() -> dict[int, str]:
    """pid -> command line of every running `tether_cli.main` process of this test suite."""
    marker = f"{SUITE_MARKER}={os.environ.get(SUITE_MARKER, '')}".encode()
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            stat = (entry / "stat").read_text()
            ours = marker in (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if "tether_cli.main" in cmd and ours and ") Z " not in stat:  # zombies are gone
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
