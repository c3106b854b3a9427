"""Process hygiene for Tether's services: no orphans, clean exits on SIGTERM.

A parent that spawns a service sets ``TETHER_PARENT_PID``; the child asks the
kernel to send it SIGTERM when that parent dies (Linux ``PR_SET_PDEATHSIG``),
so even a SIGKILLed orchestrator leaves no process behind. SIGTERM raises
SystemExit in the main thread, so ``with zenoh.open(...)`` blocks close their
sessions (a zenoh session left open keeps the process from exiting).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from types import FrameType

PARENT_ENV = "TETHER_PARENT_PID"
_PR_SET_PDEATHSIG = 1
_PARENT_POLL_S = 0.5
_GRACE_S = 10.0


def die_with_parent() -> None:
    """If started by a Tether parent, end when it ends (no-op elsewhere)."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # the parent died before prctl took effect
        sys.exit(143)
    threading.Thread(target=_watch_parent, args=(int(parent),), daemon=True,
                     name="tether-parent-watch").start()


def _watch_parent(parent: int) -> None:
    """Backstop for PDEATHSIG: SIGTERM is handled only when the main thread runs Python,
    so a process stuck in native code would outlive its parent. Give the graceful
    path a few seconds, then end the process regardless."""
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL_S)
    time.sleep(_GRACE_S)
    os._exit(143)


def _raise_exit(signum: int, _frame: FrameType | None) -> None:
    # Once: a second SIGTERM during the clean exit (a shell's trap after a kill, say) would
    # interrupt the unwinding it started, with a traceback, and lose what it writes.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    raise SystemExit(128 + signum)


def exit_on_sigterm() -> None:
    """SIGTERM (and SIGHUP) become SystemExit, unwinding every ``with`` block."""
    signal.signal(signal.SIGTERM, _raise_exit)  # (then ignored: see _raise_exit)
    signal.signal(signal.SIGHUP, _raise_exit)


def service_setup() -> None:
    """What every service process does first."""
    exit_on_sigterm()
    die_with_parent()
