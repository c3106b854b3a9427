"""From a hosts file and a scenario to the exact commands, host by host, in start order.

Stage 0 is the router, stage 1 the world and the recorder, stage 2 the agent
processes: each stage waits for the liveliness of the one before, so that no
service starts before what it talks to.
"""

from __future__ import annotations

import posixpath
from dataclasses import dataclass, field

from tether_bus.config import ZenohOptions
from tether_deploy.hosts import DEFAULT_ROOT, HostsFile, router_connect
from tether_deploy.transport import Target, default_python
from tether_orchestrator.distributed import agent_groups


@dataclass(frozen=True)
class Service:
    name: str  # its log and pid file: DIR/NAME.log, DIR/NAME.pid
    target: Target
    argv: list[str]
    stage: int
    tokens: frozenset[str] = frozenset()  # the liveliness tokens it declares, as role/id

    @property
    def spec(self) -> dict[str, object]:
        return {"name": self.name, "argv": self.argv}


@dataclass
class Plan:
    hosts: HostsFile
    run_id: str
    connect: str  # the router's endpoint
    targets: dict[str, Target]
    run_dir: str  # on the world's host
    scenario_files: dict[str, str] = field(default_factory=dict)  # host -> its scenario.json
    services: list[Service] = field(default_factory=list)

    def stage(self, k: int) -> list[Service]:
        return [s for s in self.services if s.stage == k]

    @property
    def session_options(self) -> ZenohOptions:
        """tether-deploy's own session: a client of the router."""
        return ZenohOptions(mode="client", connect=(self.connect,))

    @property
    def world_host(self) -> Target:
        return self.targets[self.hosts.world.host]


def targets_of(h: HostsFile) -> dict[str, Target]:
    root = h.log_dir or posixpath.join(DEFAULT_ROOT, h.name or "tether")
    return {name: Target(name, host, host.python or h.python or default_python(),
                         host.log_dir or posixpath.join(root, name))
            for name, host in h.hosts.items()}


def make_plan(h: HostsFile, groups: list[list[str]], run_id: str, out: str | None = None,
              world_start_timeout: float | None = None) -> Plan:
    """Every service of the run; ``groups`` come from hosts.check_against.

    ``world_start_timeout``: the world's --start-timeout (how long it waits for the
    start and then for the agents); None keeps its default, for commands typed by hand.
    """
    targets = targets_of(h)
    world_t = targets[h.world.host]
    runs = h.world.runs or posixpath.join(world_t.directory, "runs")
    run_dir = out or posixpath.join(runs, run_id)
    plan = Plan(h, run_id, router_connect(h), targets, run_dir)
    plan.scenario_files = {name: posixpath.join(t.directory, "scenario.json")
                           for name, t in targets.items()}
    plan.scenario_files[h.world.host] = posixpath.join(run_dir, "scenario.json")

    def tether(t: Target, *args: str) -> list[str]:
        return [t.python, "-m", "tether_cli.main", *args, "--run", run_id,
                "--scenario", plan.scenario_files[t.name], *_zenoh_argv(h, t, plan.connect)]

    if h.router.host is not None:
        rt = targets[h.router.host]
        listen = h.router.listen or (f"tcp/[::]:{h.router.port}",)
        argv = [rt.python, "-m", "tether_router.cli"]
        for endpoint in listen:
            argv += ["-l", endpoint]
        if rt.host.zenoh_config:
            argv += ["-c", rt.host.zenoh_config]
        plan.services.append(Service("router", rt, argv, 0))
    world = [*tether(world_t, "world"), "--out", run_dir]
    if world_start_timeout is not None:
        world += ["--start-timeout", f"{world_start_timeout:g}"]
    plan.services.append(Service("world", world_t, world, 1, frozenset({"world/world"})))
    if h.recorder is not None:
        r = h.recorder
        rec_t = targets[r.host]
        rec_dir = run_dir if r.host == h.world.host else posixpath.join(
            rec_t.directory, "runs", run_id)
        viewer = ["--viewer", r.viewer, "--viewer-bind", r.viewer_bind, "--viewer-port",
                  str(r.viewer_port), "--web-port", str(r.web_port), "--linger", repr(r.linger)]
        if r.viewer == "foxglove":
            viewer += ["--foxglove-port", str(r.foxglove_port)]
        plan.services.append(Service("recorder", rec_t,
                                     [*tether(rec_t, "recorder"), "--out", rec_dir, *viewer],
                                     1, frozenset({"recorder/recorder"})))
    for group, ids in zip(h.agents, groups, strict=True):
        t = targets[group.host]
        for chunk in agent_groups(tuple(ids), group.per_process):
            if len(chunk) == 1:
                name, which = f"agent-{chunk[0]}", ["agent", "--id", chunk[0]]
            else:
                name, which = f"host-{chunk[0]}-{chunk[-1]}", ["agents", "--ids", *chunk]
            plan.services.append(Service(name, t, tether(t, *which), 2,
                                         frozenset(f"agent/{a}" for a in chunk)))
    return plan


def _zenoh_argv(h: HostsFile, t: Target, connect: str) -> list[str]:
    argv = ["-m", h.mode, "-e", connect]
    if h.mode == "peer":
        for endpoint in t.host.listen:  # so that peers on other hosts can reach this one
            argv += ["-l", endpoint]
    if t.host.zenoh_config:
        argv += ["-c", t.host.zenoh_config]
    return argv


def recorder_dir(plan: Plan) -> str | None:
    for s in plan.services:
        if s.name == "recorder":
            return s.argv[s.argv.index("--out") + 1]
    return None
