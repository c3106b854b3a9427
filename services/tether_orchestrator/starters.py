"""Starting and stopping the service processes of a run (mosaik's "starters").

Children run in their own session (Ctrl-C reaches only the orchestrator, which
then stops the run in order), die with the orchestrator (PR_SET_PDEATHSIG, see
tether_bus.process), and write their output to ``DIR/logs/NAME.log``.

Two ways to start one: :meth:`Children.spawn` executes a command (a fresh
interpreter: ~0.5 s of imports each), :meth:`Children.fork` forks this process
and calls a function in the child (~5 ms). Forking is safe only while this
process has no other thread and no open zenoh session (zenoh is not
fork-safe), so the orchestrator forks every child before it opens its own
session, and falls back to spawning if a thread exists.

This module is the one place for what the driver (tether_orchestrator.distributed),
the supervisor and the secure bus all say about processes: their names, a
:class:`ServiceSpec`, which child of a name is the current one, and how a child
ended. It imports none of them.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from tether_bus.config import session_opened
from tether_bus.process import PARENT_ENV

# Process names: each names the log (DIR/logs/NAME.log) and, with --secure, the zenoh
# user. Agent processes are ``agent-ID`` (one agent) or ``host-FIRST-LAST`` (a host).
WORLD = "world"
RECORDER = "recorder"
ROUTER = "router"


@dataclass(frozen=True)
class ServiceSpec:
    """One service process: its name, its command line, and the same as a function."""

    name: str
    argv: list[str]
    target: Callable[[], int]
    agents: tuple[str, ...] = ()  # the agents it hosts (none for the world, the recorder)
    host: str | None = None  # its host id in the per-host wire mode


def free_port() -> int:
    """A TCP port on loopback that was free a moment ago (for the world's listener).

    Drawn at random below the kernel's ephemeral range: a port the kernel hands out
    for "port 0" (every zenoh peer's own listener, every outgoing connection) would be
    taken again by anyone within moments, and the world's bind would fail.
    """
    low = _ephemeral_low()
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randrange(max(1024, low - 12000), low)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # a crowded machine
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def tether_command(*args: str) -> list[str]:
    """The argv that runs ``tether ARGS`` with this interpreter."""
    return [sys.executable, "-m", "tether_cli.main", *args]


class Process(Protocol):
    """What :class:`Child` needs of a process: subprocess.Popen's names."""

    pid: int

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...


class ForkedProcess:
    """A forked child, with the part of Popen's interface that Children uses."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)  # waitpid has no timeout; this polls a child's exit
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


@dataclass
class Child:
    name: str
    process: Process
    log: Path

    def exited(self) -> int | None:
        return self.process.poll()

    def how_it_ended(self) -> str:
        """For a message: 'was killed by signal 9', 'exited (1)' ('exited (None)': it runs)."""
        code = self.exited()
        if code is not None and code < 0:
            return f"was killed by signal {-code}"
        return f"exited ({code})"

    def death_message(self, when: str) -> str:
        """One sentence for the user, e.g. "The world process exited (1) during the run.",
        and the end of the child's log."""
        tail = self.tail(3)
        return (f"The {self.name} process {self.how_it_ended()} {when}."
                + (f" Its log ends:\n{tail}" if tail else ""))

    def tail(self, lines: int = 5) -> str:
        """The last lines of the child's log, for an error message."""
        try:
            text = self.log.read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Children:
    """Every process a run started; :meth:`stop_all` leaves none behind."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []

    def spawn(self, name: str, argv: list[str]) -> Child:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = self.log_dir / f"{name}.log"
        env = os.environ | {PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        with log.open("wb") as out:
            process = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                env=env, start_new_session=True,
            )
        child = Child(name, process, log)
        self.children.append(child)
        return child

    def can_fork(self) -> bool:
        """Forking copies only the calling thread: safe with no other thread, no zenoh yet."""
        return hasattr(os, "fork") and threading.active_count() == 1 and not session_opened()

    def fork(self, name: str, target: Callable[[], int]) -> Child:
        """Run ``target()`` in a forked child; its return value is the exit code."""
        if not self.can_fork():
            raise RuntimeError(
                "Cannot fork a service safely: this process has another thread or has opened "
                "a zenoh session; use spawn()."
            )
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = self.log_dir / f"{name}.log"
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            _child_main(log, parent, target)
        child = Child(name, ForkedProcess(pid), log)
        self.children.append(child)
        return child

    def current(self, name: str) -> Child | None:
        """The latest process of that name (a restarted one replaces the dead one)."""
        return next((c for c in reversed(self.children) if c.name == name), None)

    def dead(self) -> list[Child]:
        """Children that have exited, with whatever code."""
        return [c for c in self.children if c.exited() is not None]

    def wait(self, child: Child, timeout: float) -> int | None:
        try:
            return child.process.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self, grace: float = 5.0) -> None:
        """SIGTERM every child still running, then SIGKILL what is left after ``grace``."""
        for c in self.children:
            if c.exited() is None:
                c.process.send_signal(signal.SIGTERM)
        end = time.monotonic() + grace
        for c in self.children:
            try:
                c.process.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.process.kill()
                c.process.wait()


def _child_main(log: Path, parent: int, target: Callable[[], int]) -> None:
    """The forked child's whole life. Nothing may escape it: an exception leaving this
    function would return into the parent's code (the orchestrator, or a test runner)
    running in the child."""
    code = 1
    try:
        os.setsid()
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        # Fresh stream objects: the parent's may hold locks taken by threads that are gone.
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        os.environ[PARENT_ENV] = str(parent)
        code = target()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                signal.signal(sig, signal.SIG_IGN)  # a late SIGTERM must not raise now
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
