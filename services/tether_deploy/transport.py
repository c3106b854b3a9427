"""How tether-deploy runs a command on a host: ssh, ``ip netns exec``, or right here.

Every remote action is one call of ``python -m tether_deploy.remote`` on the
host (see remote.py), whose JSON answer comes back on stdout. A host that
cannot be reached, or a helper that fails, is a DeployError naming the host.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from dataclasses import dataclass
from typing import Any

from tether_core.errors import DeployError
from tether_deploy.hosts import Host

CALL_TIMEOUT_S = 60.0
SSH_OPTIONS = ("-o", "BatchMode=yes", "-o", "ConnectTimeout=10")


@dataclass(frozen=True)
class Target:
    """One host of the hosts file, resolved: its name, how to reach it, its interpreter."""

    name: str
    host: Host
    python: str
    directory: str  # this deployment's logs and pid files on that host

    def describe(self) -> str:
        h = self.host
        if h.netns:
            return f"netns {h.netns}"
        return "this machine" if h.local else f"ssh {h.ssh or self.name}"

    def wrap(self, argv: list[str]) -> list[str]:
        """``argv`` as run on this host, from here."""
        h = self.host
        if h.netns:
            return ["ip", "netns", "exec", h.netns, *argv]
        if h.local:
            return argv
        # ssh hands one string to the remote shell: quote every word.
        return ["ssh", *SSH_OPTIONS, h.ssh or self.name, "--", shlex.join(argv)]

    def helper(self, *args: str) -> list[str]:
        return [self.python, "-m", "tether_deploy.remote", *args]

    def call(self, *args: str, stdin: bytes = b"", timeout: float = CALL_TIMEOUT_S) -> Any:
        """Run the helper with ``args`` on this host; its JSON answer."""
        argv = self.wrap(self.helper(*args))
        try:
            done = subprocess.run(argv, input=stdin, capture_output=True, timeout=timeout,
                                  check=False)
        except FileNotFoundError:
            raise DeployError(self.name, f"cannot run {argv[0]!r} here (is it installed?)"
                              ) from None
        except subprocess.TimeoutExpired:
            raise DeployError(self.name, f"no answer within {timeout:g} s from "
                                         f"{self.describe()}") from None
        if done.returncode != 0:
            why = done.stderr.decode(errors="replace").strip().splitlines()
            raise DeployError(self.name, f"{why[-1] if why else 'no message'} ({args[0]} via "
                                         f"{self.describe()}, exit {done.returncode})")
        try:
            return json.loads(done.stdout.decode() or "null")
        except json.JSONDecodeError:
            raise DeployError(self.name, f"unexpected answer: {done.stdout[:200]!r}") from None

    def put(self, path: str, data: bytes, new_run: bool = False) -> None:
        self.call("put", path, *(["--new-run"] if new_run else []), stdin=data)

    def start(self, specs: list[dict[str, Any]]) -> dict[str, int]:
        return dict(self.call("start", self.directory, stdin=json.dumps(specs).encode()))

    def status(self) -> dict[str, Any]:
        return dict(self.call("status", self.directory) or {})

    def stop(self, only: list[str] | None = None, keep: list[str] | None = None) -> dict[str, str]:
        args = ["stop", self.directory]
        if only:
            args += ["--only", *only]
        if keep:
            args += ["--keep", *keep]
        return dict(self.call(*args) or {})


def default_python() -> str:
    """The interpreter running tether-deploy: right for local and netns hosts, and for
    machines installed at the same path."""
    return sys.executable
