"""Runs without --secure that listen beyond loopback say so, in one line: `tether run`,
`tether router` and tether-deploy (any process that reaches such a port may publish on a
run's keys: docs/architecture.md, "Access control")."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from proctools import wait_until
from runkit import ROOT, tether
from tether_bus.security import exposed, is_loopback
from tether_orchestrator.starters import free_port

WARNING = "without access control"


@pytest.mark.parametrize(("endpoint", "local"), [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.3.0.1:1", True), ("tcp/localhost:7447", True),
    ("tcp/[::1]:7447", True), ("unixsock-stream//tmp/z.sock", True),
    ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False), ("tcp/10.0.0.1:7447", False),
    ("udp/192.168.1.2:7447#iface=eth0", False), ("tcp/example.org:7447", False)])
def test_loopback_endpoints_are_told_apart(endpoint: str, local: bool) -> None:
    assert is_loopback(endpoint) is local
    assert exposed([endpoint]) == ([] if local else [endpoint])


def test_tether_run_warns_when_it_listens_on_every_interface(tmp_path: Path) -> None:
    missing = str(tmp_path / "none.yaml")  # the warning comes before the scenario is read
    loud = tether("run", missing, "-l", "tcp/0.0.0.0:0")
    assert loud.returncode == 2 and WARNING in loud.stderr and "tcp/0.0.0.0:0" in loud.stderr
    quiet = tether("run", missing, "-l", "tcp/127.0.0.1:0")
    assert quiet.returncode == 2 and WARNING not in quiet.stderr


@pytest.mark.e2e
@pytest.mark.parametrize(("host", "warned"), [("0.0.0.0", True), ("127.0.0.1", False)])
def test_tether_router_warns_when_it_listens_on_every_interface(
        tmp_path: Path, host: str, warned: bool) -> None:
    log = tmp_path / "router.log"
    with log.open("wb") as out:
        router = subprocess.Popen(
            [sys.executable, "-m", "tether_router.cli", "-l", f"tcp/{host}:{free_port()}"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        wait_until(lambda: "listening on" in log.read_text(), 30, "the router to listen")
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=15) == 0
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()
    assert (WARNING in log.read_text()) is warned


def test_deploy_warns_for_a_router_with_no_access_control(tmp_path: Path) -> None:
    from test_deploy import GOOD, changed  # the deploy tests' hosts file

    scenario = ROOT / "scenarios" / "unicycle_rendezvous.yaml"
    for hosts, warned in ((GOOD, True), (changed(**{"router.listen": ["tcp/127.0.0.1:7447"]}),
                                          False)):
        (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(hosts))
        done = subprocess.run([str(ROOT / "deploy" / "tether-deploy"), "up", "hosts.yaml",
                               str(scenario), "--print", "--run", "lab-7"],
                              capture_output=True, text=True, timeout=60, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert (f"the router on {hosts['router']['host']} listens" in done.stderr) is warned
