"""Attached runs (tether_orchestrator.attach): services started by hand, through a router
on loopback, driven by run_attached."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from proctools import kill_all, leftovers, wait_until
from runkit import assert_same_trajectory
from scenkit import paper
from tether_bus.config import ZenohOptions
from tether_core.errors import SimulationError
from tether_orchestrator.attach import run_attached
from tether_orchestrator.starters import free_port
from tether_schemas.loading import parse_scenario
from tether_world.rundir import RunDirectory

pytestmark = pytest.mark.e2e


class Services:
    """A router and services started by hand, as a user would, all with one run id."""

    def __init__(self, tmp: Path, doc: dict, run_id: str) -> None:  # type: ignore[type-arg]
        self.tmp = tmp
        self.doc = doc
        self.run_id = run_id
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.run_dir = tmp / "run"
        run = RunDirectory.create(self.run_dir)
        self.scenario = parse_scenario(doc)
        run.write_scenario(self.scenario)
        run.close()
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self.start("router", "-m", "tether_router.cli", "-l", self.endpoint, tether=False)
        wait_until(lambda: "listening" in self.log("router"), 30, "the router")

    def start(self, name: str, *args: str, tether: bool = True) -> None:
        argv = [sys.executable, *args]
        if tether:
            argv = [sys.executable, "-m", "tether_cli.main", *args, "--run", self.run_id,
                    "--scenario", str(self.run_dir / "scenario.json"), "-m", "client",
                    "-e", self.endpoint]
        with (self.tmp / f"{name}.log").open("wb") as out:
            self.processes[name] = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                                    stdin=subprocess.DEVNULL)

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def world_and_agents(self, agents: list[str]) -> None:
        self.start("world", "world", "--out", str(self.run_dir))
        for a in agents:
            self.start(a, "agent", "--id", a)

    @property
    def options(self) -> ZenohOptions:
        return ZenohOptions(mode="client", connect=(self.endpoint,))

    def close(self) -> None:
        for p in self.processes.values():
            if p.poll() is None:
                p.kill()
            p.wait()


@pytest.fixture
def services(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Services]:
    duration = getattr(request, "param", 2.0)
    doc = paper("unicycle_rendezvous", duration, agents=4,
                realtime=5.0 if duration > 2.0 else 0.0)
    s = Services(tmp_path, doc, f"attach-{os.getpid()}-{request.node.name[-12:]}")
    try:
        yield s
    finally:
        s.close()
        try:
            wait_until(lambda: not leftovers(tmp_path), 15, "the test's processes to exit")
        finally:
            kill_all(leftovers(tmp_path))


def test_by_hand_through_a_router_equals_the_inprocess_run(services: Services) -> None:
    services.world_and_agents(["r0", "r1", "r2", "r3"])
    metrics = run_attached(services.scenario, services.run_id, services.options)
    assert metrics["status"] == "completed" and metrics["ticks"] == 20
    assert metrics["startup_s"] > 0
    for name in ("world", "r0", "r1", "r2", "r3"):  # they end by themselves after run_stop
        assert services.processes[name].wait(timeout=30) == 0, services.log(name)
    assert_same_trajectory(services.run_dir, services.doc)


def test_the_missing_services_are_named(services: Services) -> None:
    services.world_and_agents(["r0", "r1", "r2"])
    # The router logs every token: wait for those that will come, so that the short
    # deadline below is about the missing ones, not a slow start on a busy machine.
    up = [f"alive tether/{services.run_id}/alive/{k}" for k in
          ("world/world", "agent/r0", "agent/r1", "agent/r2")]
    wait_until(lambda: all(x in services.log("router") for x in up), 60, "4 services")
    with pytest.raises(SimulationError, match=r"never came alive within 3 s: r3, recorder\. "
                                              r"Were they started with --run attach-"):
        run_attached(services.scenario, services.run_id, services.options,
                     expect_recorder=True, startup_timeout=3.0)


@pytest.mark.parametrize("services", [60.0], indirect=True)
def test_a_lost_agent_stops_the_run_with_its_name(services: Services) -> None:
    services.world_and_agents(["r0", "r1", "r2", "r3"])
    killed: list[int] = []

    def progress(tick: int, total: int, note: str = "") -> None:
        if tick >= 5 and not killed:
            services.processes["r1"].send_signal(signal.SIGKILL)
            killed.append(tick)

    metrics = run_attached(services.scenario, services.run_id, services.options,
                           progress=progress)
    assert killed and metrics["status"] == "stopped"
    assert "agent r1's liveliness token went away" in metrics["stop_reason"]
    assert 5 <= metrics["ticks"] < 600


@pytest.mark.parametrize("services", [60.0], indirect=True)
def test_ctrl_c_stops_the_world_with_a_reason(services: Services) -> None:
    services.world_and_agents(["r0", "r1", "r2", "r3"])
    driver = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(services.run_dir / "scenario.json"),
         "--attach", "--run", services.run_id, "-m", "client", "-e", services.endpoint, "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    events = services.run_dir / "events.jsonl"
    wait_until(lambda: "run_start" in events.read_text(), 60, "the run to start")
    driver.send_signal(signal.SIGINT)
    _, stderr = driver.communicate(timeout=60)
    assert driver.returncode == 130, stderr
    assert services.processes["world"].wait(timeout=30) == 1  # "stopped" is not "completed"
    metrics = json.loads((services.run_dir / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and "Ctrl-C" in metrics["stop_reason"]
