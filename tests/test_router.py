"""`tether router`: clients talk through it, its log names them, it stops cleanly;
`tether run -e` through it gives the in-process trajectory, as clients and as peers."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from proctools import kill_all, leftovers, wait_until
from runkit import assert_same_trajectory, run_document
from scenkit import paper
from tether_bus.config import ZenohOptions, open_session
from tether_orchestrator.starters import free_port
from tether_router.service import stamp

pytestmark = pytest.mark.e2e


class Router:
    """`python -m tether_router.cli` on a free loopback port, its stdout in a file;
    ``connect``: another router's endpoint, for a chain of routers."""

    def __init__(self, tmp: Path, connect: str | None = None) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        tmp.mkdir(parents=True, exist_ok=True)
        self.log = tmp / "router.log"
        chain = ["-e", connect] if connect else []
        with self.log.open("wb") as out:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "tether_router.cli", "-l", self.endpoint, *chain],
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        wait_until(lambda: "listening on" in self.text(), 30, "the router to listen")

    def text(self) -> str:
        return self.log.read_text()

    def stop(self, sig: int = signal.SIGTERM) -> int:
        self.process.send_signal(sig)
        return self.process.wait(timeout=15)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[Router]:
    r = Router(tmp_path)
    try:
        yield r
    finally:
        if r.process.poll() is None:
            r.process.kill()
            r.process.wait()
        try:
            wait_until(lambda: not leftovers(tmp_path), 15, "the test's processes to exit")
        finally:
            kill_all(leftovers(tmp_path))


def client(endpoint: str) -> ZenohOptions:
    return ZenohOptions(mode="client", connect=(endpoint,))


def test_two_clients_exchange_data_and_the_log_names_them(router: Router) -> None:
    got = threading.Event()
    with open_session(client(router.endpoint)) as a, open_session(client(router.endpoint)) as b:
        zid_a, zid_b = str(a.info.zid()), str(b.info.zid())
        with b.declare_subscriber("test/router/x", lambda s: got.set()):
            # A put made before the router knows B's subscriber is dropped: repeat it.
            wait_until(lambda: (a.put("test/router/x", b"hi"), got.wait(0.05))[1], 10,
                       "data from client A to client B")
            token = a.liveliness().declare_token("tether/test-run/alive/agent/a0")
            wait_until(lambda: "alive tether/test-run/alive/agent/a0" in router.text(), 10,
                       "the router to log the token")
            token.undeclare()
        wait_until(lambda: f"join client {zid_a}" in router.text()
                   and f"join client {zid_b}" in router.text(), 10, "both joins in the log")
    wait_until(lambda: f"leave client {zid_a}" in router.text()
               and f"leave client {zid_b}" in router.text(), 10, "both leaves in the log")
    assert " from tcp/127.0.0.1:" in router.text()
    assert router.stop() == 0
    lines = router.text().splitlines()
    assert "terminated (SIGTERM)" in lines[-2]
    assert all(line[:4] == stamp()[:4] and line[23] == "Z" for line in lines), lines[:3]


def test_sigint_stops_it_cleanly(router: Router) -> None:
    assert router.stop(signal.SIGINT) == 0
    assert "interrupted (SIGINT)" in router.text()


def test_a_busy_port_is_a_one_line_error(router: Router) -> None:
    second = subprocess.run([sys.executable, "-m", "tether_router.cli", "-l", router.endpoint],
                            capture_output=True, text=True, timeout=30)
    assert second.returncode == 1
    assert "Address already in use" in second.stderr and "Traceback" not in second.stderr
    assert ".rs:" not in second.stderr  # zenoh's source locations are left out


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_tether_run_through_the_router(router: Router, tmp_path: Path, mode: str) -> None:
    doc = paper("unicycle_rendezvous", 2.0, agents=4)
    out = run_document(doc, tmp_path, "--no-recorder", "-m", mode, "-e", router.endpoint,
                       timeout=120)
    assert_same_trajectory(out, doc)
    # world, 4 agents and the orchestrator, each its own node of the router
    assert router.text().count(f"join {mode} ") >= 6
