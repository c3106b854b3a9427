"""A few "machines" on one box for multi-host tests: network namespaces on a bridge.

Each namespace gets loopback and one veth into a bridge in the root namespace,
with an address in 198.18.0.0/24 (RFC 2544's benchmarking range, never a real
network); the bridge itself has no address, so nothing in the root namespace
can send to them, and nothing here leaves the box. Names carry a random
suffix, so parallel runs and leftovers of a crashed run never clash.

:meth:`Lab.close` kills every process in the namespaces and removes links,
namespaces and bridge, whatever state they are in. :func:`require` skips a test
where namespaces cannot be made, and fails it under CI, which must make them.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from proctools import in_ci

SUBNET = "198.18.0"
PREFIX = 24


class Unavailable(Exception):
    """This machine cannot make namespaces (not root, no iproute2, a locked-down container)."""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check,
                          timeout=30)


def probe() -> None:
    """Unavailable, with the reason, if namespaces, veths or bridges cannot be made here."""
    if shutil.which("ip") is None:
        raise Unavailable("the `ip` command (iproute2) is not installed")
    tag = secrets.token_hex(3)
    ns, bridge, veth = f"tprobe{tag}", f"tpbr{tag}", f"tpv{tag}"
    steps = [("netns", "add", ns), ("netns", "exec", ns, "true"),
             ("link", "add", bridge, "type", "bridge"),
             ("link", "add", veth, "type", "veth", "peer", "name", f"tpw{tag}")]
    try:
        for step in steps:
            done = ip(*step, check=False)
            if done.returncode != 0:
                raise Unavailable(f"`ip {' '.join(step)}` failed: {done.stderr.strip()}")
    finally:
        ip("link", "del", veth, check=False)
        ip("link", "del", bridge, check=False)
        ip("netns", "del", ns, check=False)


def require() -> None:
    """Return if namespaces can be made here. Otherwise skip the test with the reason,
    or, under CI (proctools.in_ci), fail it: CI runs .ci/run as root with iproute2, so
    a namespace refused there (no CAP_NET_ADMIN, no `ip`) is a broken CI machine, not a
    test to skip."""
    try:
        probe()
    except Unavailable as exc:
        reason = str(exc)
    else:
        return
    if in_ci():
        pytest.fail(f"CI must be able to make network namespaces: {reason}", pytrace=False)
    pytest.skip(f"network namespaces are not available here: {reason}")


@dataclass
class Lab:
    """Namespaces by role name, e.g. ``lab.add("hub")`` -> its address 198.18.0.1."""

    tag: str = field(default_factory=lambda: secrets.token_hex(3))
    addresses: dict[str, str] = field(default_factory=dict)
    namespaces: dict[str, str] = field(default_factory=dict)
    _links: list[str] = field(default_factory=list)
    _bridge: str | None = None
    _started: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def _ensure_bridge(self) -> str:
        if self._bridge is None:
            name = f"tbr{self.tag}"
            ip("link", "add", name, "type", "bridge")
            self._bridge = name
            ip("link", "set", name, "up")
        return self._bridge

    def add(self, role: str) -> str:
        """A namespace with loopback and an address on the bridge; its address."""
        bridge = self._ensure_bridge()
        k = len(self.namespaces) + 1
        ns, outside, inside = f"t{self.tag}{role}", f"tv{self.tag}{k}", f"tp{self.tag}{k}"
        ip("netns", "add", ns)
        self.namespaces[role] = ns
        ip("link", "add", outside, "type", "veth", "peer", "name", inside)
        self._links.append(outside)
        ip("link", "set", outside, "master", bridge)
        ip("link", "set", outside, "up")
        ip("link", "set", inside, "netns", ns)
        address = f"{SUBNET}.{k}"
        ip("-n", ns, "link", "set", inside, "name", "eth0")
        ip("-n", ns, "addr", "add", f"{address}/{PREFIX}", "dev", "eth0")
        ip("-n", ns, "link", "set", "eth0", "up")
        ip("-n", ns, "link", "set", "lo", "up")
        self.addresses[role] = address
        return address

    def argv(self, role: str, *command: str) -> list[str]:
        return ["ip", "netns", "exec", self.namespaces[role], *command]

    def start(self, role: str, command: list[str], log: Path) -> subprocess.Popen[bytes]:
        """``command`` in ``role``'s namespace, its output to ``log``."""
        with log.open("wb") as out:
            process = subprocess.Popen(self.argv(role, *command), stdin=subprocess.DEVNULL,
                                       stdout=out, stderr=subprocess.STDOUT,
                                       env=os.environ | {"PYTHONUNBUFFERED": "1"})
        self._started.append(process)
        return process

    def pids(self) -> dict[str, list[int]]:
        """Every process in each namespace (``ip netns pids``)."""
        out = {}
        for role, ns in self.namespaces.items():
            done = ip("netns", "pids", ns, check=False)
            out[role] = [int(p) for p in done.stdout.split()]
        return out

    def close(self) -> None:
        """Kill what runs inside, then remove every link, namespace and the bridge."""
        for pids in self.pids().values():
            for pid in pids:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        for process in self._started:  # reap them: no zombie outlives the test
            process.kill()
            process.wait(timeout=30)
        for link in self._links:  # removing one end of a veth removes both
            ip("link", "del", link, check=False)
        for ns in self.namespaces.values():
            ip("netns", "del", ns, check=False)
        if self._bridge is not None:
            ip("link", "del", self._bridge, check=False)
