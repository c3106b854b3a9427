"""Starting and stopping the service processes of a run (mosaik's "starters").

Children run in their own session (Ctrl-C reaches only the orchestrator, which
then stops the run in order), die with the orchestrator (PR_SET_PDEATHSIG, see
tether_bus.process), and write their output to ``DIR/logs/NAME.log``.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tether_bus.process import PARENT_ENV


def free_port() -> int:
    """A TCP port on loopback that was free a moment ago (for the world's listener)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def tether_command(*args: str) -> list[str]:
    """The argv that runs ``tether ARGS`` with this interpreter."""
    return [sys.executable, "-m", "tether_cli.main", *args]


@dataclass
class Child:
    name: str
    process: subprocess.Popen[bytes]
    log: Path

    def exited(self) -> int | None:
        return self.process.poll()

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
