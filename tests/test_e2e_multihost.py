"""Several "machines" (network namespaces on a bridge, see netlab.py) running one scenario.

A router in one namespace, the world (and the recorder) in another, agents
split over two more, the orchestrator in a fifth and a live viewer in a sixth;
every address is in 198.18.0.0/24 and nothing is reachable from outside. The
trajectory must equal the in-process run's, bit for bit. Needs root (or
CAP_NET_ADMIN) and iproute2; skipped, with the reason, where namespaces are
not allowed, except under CI, where that is a failure (netlab.require).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

import netlab
from netlab import Lab
from proctools import wait_until
from runkit import ROOT, assert_same_trajectory
from scenkit import paper
from tether_schemas.loading import parse_scenario
from tether_world.rundir import RunDirectory

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
PY = sys.executable
RERUN = str(Path(sys.executable).parent / "rerun")
DEPLOY = str(ROOT / "deploy" / "tether-deploy")
ROLES = ("hub", "sim", "e1", "e2", "ctl", "view")


@pytest.fixture
def lab() -> Iterator[Lab]:
    """Six namespaces; everything started in them is killed and every link removed,
    whatever the test did."""
    netlab.require()
    lab = Lab()
    try:
        for role in ROLES:
            lab.add(role)
        yield lab
    finally:
        lab.close()


def small_scenario() -> dict:  # type: ignore[type-arg]
    return paper("unicycle_rendezvous", 2.0, agents=4)


def test_services_started_by_hand_on_four_hosts(lab: Lab, tmp_path: Path) -> None:
    """Clients of a router; `tether run --attach`'s logic drives; a viewer attaches live."""
    doc = small_scenario()
    run_dir = tmp_path / "run"
    scenario_run = RunDirectory.create(run_dir)
    scenario_run.write_scenario(parse_scenario(doc))
    scenario_run.close()
    scenario = str(run_dir / "scenario.json")
    a = lab.addresses
    endpoint = f"tcp/{a['hub']}:7447"
    run_id = "multihost-by-hand"
    logs = tmp_path / "logs"
    logs.mkdir()

    def tether(*args: str) -> list[str]:
        return [PY, "-m", "tether_cli.main", *args, "--run", run_id, "--scenario", scenario,
                "-m", "client", "-e", endpoint]

    lab.start("hub", [PY, "-m", "tether_router.cli", "-l", endpoint], logs / "router.log")
    wait_until(lambda: "listening" in (logs / "router.log").read_text(), 30, "the router")
    services = [lab.start("sim", [*tether("world"), "--out", str(run_dir)], logs / "world.log")]
    services.append(lab.start("sim", [
        *tether("recorder"), "--out", str(run_dir), "--viewer", "serve",
        "--viewer-bind", a["sim"], "--viewer-port", "9876", "--linger", "2"],
        logs / "recorder.log"))
    services.append(lab.start("e1", tether("agents", "--ids", "r0", "r1"), logs / "e1.log"))
    services += [lab.start("e2", tether("agent", "--id", r), logs / f"{r}.log")
                 for r in ("r2", "r3")]
    # The viewer attaches once the recorder serves (it buffers: nothing is missed).
    wait_until(lambda: "attach viewers" in (logs / "recorder.log").read_text(), 60,
               "the recorder's gRPC server")
    viewer = lab.start("view", [RERUN, "--port", "9877", "--save", str(tmp_path / "recv.rrd"),
                                f"rerun+http://{a['sim']}:9876/relay"], logs / "viewer.log")
    report = tmp_path / "ctl"
    driver = subprocess.run(
        lab.argv("ctl", PY, "-m", "tether_cli.main", "run", scenario, "--attach", "--run", run_id,
                 "-m", "client", "-e", endpoint, "--out", str(report), "-q",
                 "--expect-recorder"),
        capture_output=True, text=True, timeout=120)
    assert driver.returncode == 0, driver.stderr
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == 20
    for process in services:
        assert process.wait(timeout=60) == 0
    assert_same_trajectory(run_dir, doc)
    joins = [x for x in (logs / "router.log").read_text().splitlines() if "join client" in x]
    for role in ("sim", "e1", "e2", "ctl"):  # the router names each host's clients
        assert any(f" from tcp/{a[role]}:" in x for x in joins), (role, joins)
    assert viewer.wait(timeout=60) == 0, (logs / "viewer.log").read_text()
    assert (tmp_path / "recv.rrd").stat().st_size > 1000
    verify = subprocess.run([RERUN, "rrd", "verify", str(tmp_path / "recv.rrd")],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_deploy_script_up_and_down_in_peer_mode(lab: Lab, tmp_path: Path) -> None:
    """tether-deploy with netns hosts: peers that listen on their own addresses."""
    doc = small_scenario()
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    ns, a = lab.namespaces, lab.addresses
    hosts = {
        "name": "multihost", "mode": "peer", "log_dir": str(tmp_path / "hosts"),
        "hosts": {
            "hub": {"netns": ns["hub"], "address": a["hub"]},
            **{r: {"netns": ns[r], "listen": [f"tcp/{a[r]}:0"]} for r in ("sim", "e1", "e2")},
        },
        "router": {"host": "hub"},
        "world": {"host": "sim"},
        "agents": [{"host": "e1", "ids": ["r0", "r1"], "per_process": 2}, {"host": "e2"}],
        "recorder": {"host": "sim"},
    }
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(hosts))
    out = tmp_path / "run"
    up = subprocess.run(lab.argv("ctl", DEPLOY, "up", str(tmp_path / "hosts.yaml"),
                                 str(tmp_path / "s.yaml"), "--out", str(out), "-q"),
                        capture_output=True, text=True, timeout=180)
    assert up.returncode == 0, up.stdout + up.stderr
    assert_same_trajectory(out, doc)
    assert "router keeps running" in up.stdout
    assert (out / "recording.rrd").stat().st_size > 1000
    down = subprocess.run([DEPLOY, "down", str(tmp_path / "hosts.yaml")], capture_output=True,
                          text=True, timeout=60)
    assert down.returncode == 0, down.stdout + down.stderr
    assert "router stopped" in down.stdout
    assert all(not pids for pids in lab.pids().values()), lab.pids()
    status = subprocess.run([DEPLOY, "status", str(tmp_path / "hosts.yaml")],
                            capture_output=True, text=True, timeout=60)
    assert status.stdout.count("nothing running") == 4, status.stdout
