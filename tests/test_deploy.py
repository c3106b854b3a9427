"""tether-deploy: the hosts file's validation, the commands it plans, the remote helper,
the ssh transport's quoting, and `up`/`down` on this machine (hosts with `local: true`)."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from proctools import wait_until
from runkit import assert_same_trajectory
from scenkit import ROOT, SCENARIOS, paper
from tether_core.errors import HostsError
from tether_deploy import remote
from tether_deploy.hosts import HostsFile, check_against, load_hosts
from tether_deploy.plan import make_plan
from tether_deploy.transport import Target
from tether_orchestrator.starters import free_port

DEPLOY = str(ROOT / "deploy" / "tether-deploy")
AGENTS = ("r0", "r1", "r2", "r3")
GOOD: dict[str, Any] = {
    "name": "lab",
    "hosts": {"hub": {"ssh": "tether@10.0.0.1"}, "sim": {"ssh": "tether@10.0.0.2"},
              "edge1": {}, "edge2": {"netns": "edge2ns", "address": "10.0.0.4"}},
    "router": {"host": "hub"},
    "world": {"host": "sim"},
    "recorder": {"host": "sim", "viewer": "serve", "viewer_bind": "0.0.0.0"},
    "agents": [{"host": "edge1", "ids": ["r0", "r1", "r2"], "per_process": 3},
               {"host": "edge2"}],
}


def problems(tmp_path: Path, doc: Any, agents: tuple[str, ...] = AGENTS) -> list[str]:
    path = tmp_path / "hosts.yaml"
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    try:
        check_against(load_hosts(path), agents, str(path))
    except HostsError as exc:
        return [line.removeprefix(f"{path}: ") for line in exc.lines()]
    return []


def changed(**edits: Any) -> dict[str, Any]:
    """GOOD with dotted-path edits, e.g. changed(**{"hosts.edge1": {"nets": "x"}})."""
    doc = copy.deepcopy(GOOD)
    for dotted, value in edits.items():
        *parents, leaf = dotted.split(".")
        node = doc
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        node[int(leaf) if leaf.isdigit() else leaf] = value
    return doc


def test_the_example_is_valid_and_plans_every_service(tmp_path: Path) -> None:
    assert problems(tmp_path, GOOD) == []
    hosts = load_hosts(tmp_path / "hosts.yaml")
    plan = make_plan(hosts, check_against(hosts, AGENTS, "x"), "lab-1")
    names = [(s.stage, s.target.name, s.name) for s in plan.services]
    assert names == [(0, "hub", "router"), (1, "sim", "world"), (1, "sim", "recorder"),
                     (2, "edge1", "host-r0-r2"), (2, "edge2", "agent-r3")]
    assert plan.connect == "tcp/10.0.0.1:7447"  # from the ssh destination
    world = plan.services[1].argv
    assert world[world.index("--out") + 1] == "/tmp/tether-deploy/lab/sim/runs/lab-1"
    assert world[-6:-2] == ["-m", "client", "-e", "tcp/10.0.0.1:7447"]
    edge1 = plan.targets["edge1"]
    assert edge1.wrap(["echo", "a b"])[-3:] == ["edge1", "--", "echo 'a b'"]  # ssh edge1
    assert plan.targets["edge2"].wrap(["echo"]) == ["ip", "netns", "exec", "edge2ns", "echo"]


def test_a_router_that_is_already_running_is_only_connected_to(tmp_path: Path) -> None:
    doc = changed(router={"connect": "tcp/10.0.0.9:7447"})
    assert problems(tmp_path, doc) == []
    hosts = load_hosts(tmp_path / "hosts.yaml")
    plan = make_plan(hosts, check_against(hosts, AGENTS, "x"), "lab-2", world_start_timeout=90)
    assert plan.stage(0) == [] and plan.connect == "tcp/10.0.0.9:7447"
    assert plan.services[0].argv[-2:] == ["--start-timeout", "90"]


@pytest.mark.parametrize(("edits", "expected"), [
    ({"hosts.edge1": {"nets": "x"}}, "hosts.edge1.nets: unknown key 'nets'"),
    ({"hosts.edge1": {"ssh": "a@b", "local": True}},
     "hosts.edge1: give one of ssh, netns, local; got ssh and local"),
    ({"hosts.edge1": {"netns": "bad name"}}, "hosts.edge1.netns: expected a name of letters"),
    ({"agents.1.host": "edge9"}, "agents[1].host: unknown host 'edge9'"),
    ({"router": {"port": 7447}}, "router: give host (tether-deploy starts the router there)"),
    ({"router.connect": "10.0.0.1:7447"}, "router.connect: expected a zenoh endpoint like"),
    ({"router.host": "edge2", "hosts.edge2": {"netns": "n"}},
     "hosts.edge2.address: required for the router's host"),
    ({"hosts.hub": {"local": True}}, "router.connect: tcp/127.0.0.1:7447 is a loopback address, "
                                     "which edge1, edge2, sim cannot reach"),
    ({"mode": "peer"}, "hosts.edge1.listen: required in peer mode"),
    ({"mode": "mesh"}, "mode: Input should be 'client' or 'peer'"),
    ({"agents.0.ids": ["r0", "r9"]}, "agents[0].ids[1]: no agent 'r9' in the scenario"),
    ({"agents.1": {"host": "edge2", "ids": ["r0"]}},
     "agents[1].ids[0]: agent 'r0' is placed twice (also at agents[0].ids[0])"),
    ({"agents.1": {"host": "edge2", "count": 2}}, "agents[1].count: 2 agents wanted, only 1 left"),
    ({"agents.0.per_process": 0}, "agents[0].per_process: Input should be greater than or equal"),
    ({"agents": [{"host": "edge1", "ids": ["r0"]}]},
     "agents: 3 agent(s) of the scenario are on no host: r1, r2, r3"),
    ({"hosts.edge1": {"log_dir": "logs"}}, "hosts.edge1.log_dir: expected an absolute path"),
    ({"recorder.viewer_port": 70000}, "recorder.viewer_port: Input should be less than or equal"),
])
def test_each_problem_names_its_field(tmp_path: Path, edits: dict[str, Any],
                                      expected: str) -> None:
    found = problems(tmp_path, changed(**edits))
    assert any(p.startswith(expected) for p in found), found


def test_missing_sections_and_non_yaml(tmp_path: Path) -> None:
    doc = {k: v for k, v in GOOD.items() if k != "world"}
    assert "world: Field required" in problems(tmp_path, doc)
    assert problems(tmp_path, "hosts: [unclosed")[0].startswith("not YAML")
    assert problems(tmp_path, "- a list")[0].startswith("expected a mapping")


def test_bad_input_exits_2_naming_the_field_without_a_traceback(tmp_path: Path) -> None:
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(changed(**{"agents.1.host": "nowhere"})))
    scenario = SCENARIOS / "unicycle_rendezvous.yaml"
    done = subprocess.run([DEPLOY, "up", str(tmp_path / "hosts.yaml"), str(scenario)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "agents[1].host: unknown host 'nowhere'" in done.stderr
    assert "Traceback" not in done.stderr


def test_print_shows_each_hosts_command_in_order(tmp_path: Path) -> None:
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(GOOD))
    doc = paper("unicycle_rendezvous", agents=4)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    done = subprocess.run([DEPLOY, "up", "hosts.yaml", "s.yaml", "--print", "--run", "lab-7"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    text = done.stdout
    order = [text.index(s) for s in ("-m tether_router.cli -l 'tcp/[::]:7447'",
                                     "tether_cli.main world --run lab-7",
                                     "tether_cli.main recorder --run lab-7",
                                     "tether_cli.main agents --ids r0 r1 r2 --run lab-7",
                                     "tether_cli.main agent --id r3 --run lab-7",
                                     "--attach --run lab-7 --expect-recorder")]
    assert order == sorted(order)
    assert (tmp_path / "lab-7.scenario.json").exists()  # to copy to the hosts
    assert "on edge2 (netns edge2ns)" in text


def test_remote_helper_starts_reports_and_stops(tmp_path: Path) -> None:
    pids = remote.start(tmp_path, [{"name": "sleeper", "argv": ["sleep", "60"]}])
    state = remote.status(tmp_path)["sleeper"]
    assert state["alive"] and state["pid"] == pids["sleeper"]
    with pytest.raises(SystemExit, match="already running: sleeper"):
        remote.start(tmp_path, [{"name": "sleeper", "argv": ["sleep", "60"]}])
    assert remote.stop(tmp_path, [], [], grace=5.0)["sleeper"].startswith("stopped")
    assert not (tmp_path / "sleeper.pid").exists()
    # A pid file whose process is gone, or whose pid now belongs to another process.
    (tmp_path / "old.pid").write_text(f"{os.getpid()} 1\n")
    assert remote.status(tmp_path)["old"]["alive"] is False
    assert remote.stop(tmp_path, [], [], grace=1.0) == {"old": "not running"}


def test_the_ssh_transport_quotes_every_word(tmp_path: Path) -> None:
    """A stand-in `ssh` that runs the remote command with sh, as sshd would."""
    fake = tmp_path / "bin" / "ssh"
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\nwhile [ "$1" != "--" ]; do shift; done; shift\n'
                    'exec sh -c "$1"\n')
    fake.chmod(0o755)
    odd = tmp_path / "a dir with 'quotes' and $dollars"
    target = Target("far", HostsFile.model_validate(GOOD).hosts["hub"], sys.executable, str(odd))
    env = {"PATH": f"{fake.parent}:{os.environ['PATH']}"}
    old = os.environ.copy()
    os.environ.update(env)
    try:
        target.put(str(odd / "f.txt"), b"payload")
        assert target.start([{"name": "s", "argv": ["sleep", "30"]}])["s"] > 0
        assert target.status()["s"]["alive"]
        assert target.stop()["s"].startswith("stopped")
    finally:
        os.environ.clear()
        os.environ.update(old)
    assert (odd / "f.txt").read_bytes() == b"payload"


def processes_under(path: Path) -> list[int]:
    """Processes whose working directory is inside ``path`` (every deployed service's is)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and str(path) in os.readlink(entry / "cwd"):
                found.append(int(entry.name))
        except OSError:
            continue
    return found


@pytest.mark.e2e
def test_up_and_down_on_this_machine(tmp_path: Path) -> None:
    doc = paper("unicycle_rendezvous", 2.0, agents=4)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    port = free_port()
    hosts = {"log_dir": str(tmp_path / "hosts"),
             "hosts": {"a": {"local": True}, "b": {"local": True}},
             "router": {"host": "a", "port": port, "listen": [f"tcp/127.0.0.1:{port}"]},
             "world": {"host": "a"},
             "agents": [{"host": "a", "count": 2, "per_process": 2}, {"host": "b"}]}
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(hosts))
    try:
        up = subprocess.run([DEPLOY, "up", "hosts.yaml", "s.yaml", "-q", "--out", "run"],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert up.returncode == 0, up.stdout + up.stderr
        assert "logs in " + str(tmp_path / "hosts" / "b") in up.stdout
        assert_same_trajectory(tmp_path / "run", doc)
        assert (tmp_path / "hosts" / "b" / "agent-r3.log").exists()
        again = subprocess.run([DEPLOY, "up", "hosts.yaml", "s.yaml", "-q", "--out", "run"],
                               capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert again.returncode == 1 and "already holds a run" in again.stderr
        down = subprocess.run([DEPLOY, "down", "hosts.yaml"], capture_output=True, text=True,
                              timeout=60, cwd=tmp_path)
        assert down.returncode == 0 and "a: router stopped" in down.stdout, down.stdout
        assert processes_under(tmp_path) == []
    finally:
        subprocess.run([DEPLOY, "down", str(tmp_path / "hosts.yaml")], capture_output=True,
                       timeout=60)


@pytest.mark.e2e
def test_a_service_that_dies_at_start_is_named_with_its_host_and_log(tmp_path: Path) -> None:
    port = free_port()
    hosts = {"log_dir": str(tmp_path / "hosts"),
             "hosts": {"a": {"local": True},
                       "b": {"local": True, "zenoh_config": str(tmp_path / "missing.json5")}},
             "router": {"host": "a", "port": port, "listen": [f"tcp/127.0.0.1:{port}"]},
             "world": {"host": "a"}, "agents": [{"host": "b"}]}
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(hosts))
    scenario = SCENARIOS / "unicycle_rendezvous.yaml"
    try:
        up = subprocess.run([DEPLOY, "up", "hosts.yaml", str(scenario), "-q"],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert up.returncode == 1
        assert "tether-deploy: host b: agent-r" in up.stderr and "is not running" in up.stderr
        assert "No such file" in up.stderr  # the log's last lines: zenoh's error
        assert "stopping what this run started" in up.stdout
        wait_until(lambda: processes_under(tmp_path) == [], 15, "every service to be stopped")
    finally:
        subprocess.run([DEPLOY, "down", str(tmp_path / "hosts.yaml")], capture_output=True,
                       timeout=60)


def test_a_dead_recorder_is_a_warning_any_other_service_an_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tether_core.errors import DeployError
    from tether_deploy import lifecycle

    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(GOOD))
    hosts = load_hosts(tmp_path / "hosts.yaml")
    plan = make_plan(hosts, check_against(hosts, AGENTS, "x"), "lab-3")
    by_name = {s.name: s for s in plan.services}
    dead = [by_name["recorder"]]
    monkeypatch.setattr(lifecycle, "dead_services", lambda services: [
        (s, f"{s.name} is not running") for s in services if s in dead])
    expected = {"world/world", "recorder/recorder"}
    said: list[str] = []
    check = lifecycle.HostCheck(list(plan.stage(1)), expected, said.append)
    assert check.dead() == [] and expected == {"world/world"}
    assert "the run goes on without a recording" in said[0]
    dead.append(by_name["world"])
    check.checked = 0.0
    with pytest.raises(DeployError, match="host sim: world is not running"):
        check.dead()
