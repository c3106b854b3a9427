"""The distributed run: world and agents as processes on Zenoh, started and stopped here.

1. Write the run directory's scenario.json; choose a run id and a loopback port.
2. Start the recorder if asked (it writes DIR/recording.rrd), the world
   (listening on the port), then the agents (connecting to it; one per process,
   or hosts of ``agents_per_process``).
3. Wait for every liveliness token until the start-up deadline; name the ones
   that never came. Outside agents (``external``: agents this run does not start, such
   as robots or programs in other languages, docs/agents.md) are waited for like the
   others, after the orchestrator has said what they need (tether_orchestrator.runid).
4. Tell the world to start and follow the run until the world's process exits
   (tether_orchestrator.follow, with this run's side: :class:`OwnProcesses`, the
   supervisor and the processes it restarts; see :meth:`Watch.over`).
5. On an agent process that cannot be kept alive, or Ctrl-C: make the world
   finish the run directory (stop with a reason); then give the recorder time to
   log the end, stop every process, and add to metrics.json how the run was made.

The recorder never holds the run back: its death is not a reason to stop, and
the world does not wait for it (it is only a subscriber); the supervisor
restarts it, and it catches up from the world's history.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tether_bus import keys
from tether_bus.codec import pack
from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import SimulationError
from tether_orchestrator.follow import (
    RECORDER_TOKEN,
    STOP_GRACE_S,
    WORLD_TOKEN,
    Follower,
    Progress,
    Say,
    Watch,
    await_tokens,
)
from tether_orchestrator.runid import (
    new_run_id,
    outside_agent_notes,
    outside_problems,
    reach_line,
    run_id_problem,
)
from tether_orchestrator.secure import ORCHESTRATOR, SecureBus
from tether_orchestrator.starters import (
    RECORDER,
    ROUTER,
    WORLD,
    Child,
    Children,
    ServiceSpec,
    free_port,
    tether_command,
)
from tether_orchestrator.supervisor import Supervisor
from tether_world.rundir import RunDirectory
from tether_world.runread import read_events
from tether_world.service import host_groups
from tether_world.simulation import RunOutcome
from tether_world.ticklog import LOG_NAME

if TYPE_CHECKING:
    from tether_recorder.options import ViewerOptions
    from tether_schemas.scenario import Scenario

# After the world has finished: how long the recorder may take to log the rest.
RECORDER_GRACE = 60.0


def agent_groups(agent_ids: tuple[str, ...], per_process: int) -> list[list[str]]:
    return [list(agent_ids[k : k + per_process]) for k in range(0, len(agent_ids), per_process)]


def run_distributed(
    scenario: Scenario,
    run: RunDirectory,
    zenoh_options: ZenohOptions,
    *,
    agents_per_process: int = 1,
    startup_timeout: float = 30.0,
    progress: Progress | None = None,
    on_started: Callable[[Children], None] | None = None,
    recorder: ViewerOptions | None = None,
    say: Say | None = None,
    secure: bool = False,
    wire: str = "per-agent",
    run_id: str | None = None,
    external: Collection[str] = (),
    paused: bool = False,
) -> RunOutcome:
    """Run ``scenario`` as services; the world writes ``run``'s data.

    ``recorder``: start the recorder service with these viewer options (None:
    no recorder). ``say`` gets warnings (the recorder died, its viewer was
    unavailable). ``on_started`` sees the started processes (tests use it to
    kill one). ``secure``: every session is a client of a router started for the
    run, which authenticates it and enforces its access rules (tether_orchestrator.secure;
    ``zenoh_options`` are then unused). ``run_id``: the run's id (default: the
    scenario's name and 8 random hex digits). ``external``: agents not started here,
    waited for like the others (outside agents, docs/agents.md); what they need to join
    goes to ``say`` before the wait (not with ``secure`` or the per-host wire).
    ``paused``: the world holds the clock at tick 0 until `tether ctl RUN resume` or
    `step`.
    """
    problems = outside_problems(scenario, external)
    if external and (secure or wire == "per-host"):
        problems.append("outside agents need the per-agent wire and no --secure")
    if run_id is not None and run_id_problem(run_id):
        problems.append(run_id_problem(run_id))
    if problems:
        raise ValueError("; ".join(problems))
    wanted = set(external)
    external = [a for a in scenario.agent_ids if a in wanted]  # in scenario order
    run.write_scenario(scenario)
    run.close()  # from here on the world appends to events.jsonl
    run_id = run_id or new_run_id(scenario.name)
    scenario_file = str(run.path / "scenario.json")
    bus = SecureBus.for_run(run.path, run_id) if secure else None
    if bus is not None:
        world_opts, child_opts = bus.options(WORLD), bus.options(ORCHESTRATOR)
    elif zenoh_options.connect or zenoh_options.config:
        world_opts = child_opts = zenoh_options
    else:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        world_opts = zenoh_options.with_(listen=(endpoint,))
        child_opts = zenoh_options.with_(connect=(endpoint,))
    outside = set(external)
    children = Children(run.path / "logs")
    started = time.perf_counter()
    try:
        # Every child first: forking is only safe before our own zenoh session exists.
        fork = children.can_fork()
        specs = service_specs(scenario, run_id, Path(scenario_file), run.path,
                              world_opts, child_opts, agents_per_process, recorder,
                              None if bus is None else bus.options,
                              per_host_wire=wire == "per-host", external=outside,
                              paused=paused)
        if bus is not None:  # first: the others retry until it listens
            specs.insert(0, bus.router_spec(specs, startup_timeout))
        for spec in specs:
            if fork:
                children.fork(spec.name, spec.target)
            else:
                children.spawn(spec.name, spec.argv)
        world = next(c for c in children.children if c.name == WORLD)
        if on_started is not None:
            on_started(children)
        if bus is not None:
            bus.wait_for_router(children.children[0], startup_timeout)
        (say or _ignore)(reach_line(run_id, child_opts, run.path if bus else None, paused))
        if external:  # before the wait: without this, nobody knows where to join
            for line in outside_agent_notes(run_id, external, child_opts):
                (say or _ignore)(line)
        with open_session(child_opts) as session:
            startup, watch = _drive(session, scenario, run_id, world, children,
                                    startup_timeout, progress, started, say or _ignore, specs,
                                    external)
        _await_recorder(children, recorder, watch, say or _ignore)
    finally:
        children.stop_all()
        if bus is not None:
            bus.remove()
    outcome = _read_outcome(run.path, world, watch.tick,
                            how_made(wire, specs, children, external))
    outcome.metrics["startup_s"] = startup
    outcome.metrics.setdefault("faults", {}).update(_process_fault_counts(run.path))
    _write_metrics(run.path, outcome.metrics)
    return outcome


def how_made(wire: str, specs: list[ServiceSpec], children: Children,
             external: Collection[str] = ()) -> dict[str, Any]:
    """For metrics.json: how the run was made, so that a test can tell a distributed run
    from an in-process one. ``agent_processes``: those started at the start (agents or
    agent hosts); ``processes_started``: every process, router, recorder, world and
    restarts included; ``external_agents`` (only if there were any): the outside agents,
    in scenario order."""
    made: dict[str, Any] = {"wire": wire, "agent_processes": sum(1 for s in specs if s.agents),
                            "processes_started": len(children.children)}
    if external:
        made["external_agents"] = list(external)
    return made


def _write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    (path / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n",
                                       encoding="utf-8")


def service_specs(
    scenario: Scenario, run_id: str, scenario_file: Path, out: Path,
    world_opts: ZenohOptions, child_opts: ZenohOptions, per_process: int,
    recorder: ViewerOptions | None = None,
    options_of: Callable[[str], ZenohOptions] | None = None,
    per_host_wire: bool = False,
    external: Collection[str] = (),
    paused: bool = False,
) -> list[ServiceSpec]:
    """The recorder (if any) first, so that it is subscribed before state 0 exists; then
    the world; then the agent processes (one agent each, or hosts). ``options_of``: each
    process's own options by its name, instead of ``child_opts`` (``--secure``).
    ``external``: agents started elsewhere (outside agents): the others are grouped into
    processes as if those were not in the scenario (per-agent wire only)."""
    specs = []
    if recorder is not None:
        rec_opts = child_opts if options_of is None else options_of(RECORDER)
        specs.append(ServiceSpec(
            RECORDER,
            tether_command("recorder", "--run", run_id, "--scenario", str(scenario_file),
                           "--out", str(out), *recorder.argv(), *rec_opts.argv()),
            lambda: _recorder_target(scenario, run_id, out, rec_opts, recorder),
        ))
    specs.append(ServiceSpec(
        WORLD,
        tether_command("world", "--run", run_id, "--scenario", str(scenario_file),
                       "--out", str(out), *world_opts.argv(),
                       *(["--agents-per-host", str(per_process)] if per_host_wire else []),
                       *(["--paused"] if paused else [])),
        lambda: _world_target(scenario, run_id, out, world_opts,
                              per_process if per_host_wire else 0, paused),
    ))
    # The world names the hosts of the per-host wire by the same rule (host_groups).
    hosts = [h for h, _, _ in host_groups(scenario.agent_ids, per_process)]
    started_here = tuple(a for a in scenario.agent_ids if a not in external)
    for g, ids in enumerate(agent_groups(started_here, per_process)):
        name = f"agent-{ids[0]}" if len(ids) == 1 else f"host-{ids[0]}-{ids[-1]}"
        which = ["agent", "--id", ids[0]] if len(ids) == 1 else ["agents", "--ids", *ids]
        host = hosts[g] if per_host_wire else None
        if host is not None:
            which = ["agents", "--ids", *ids, "--host", host]
        opts = child_opts if options_of is None else options_of(name)
        specs.append(ServiceSpec(
            name,
            tether_command(*which, "--run", run_id, "--scenario", str(scenario_file),
                           *opts.argv()),
            lambda ids=ids, opts=opts, host=host: _host_target(  # type: ignore[misc]
                scenario, run_id, ids, opts, host),
            tuple(ids),
            host,
        ))
    return specs


def _world_target(scenario: Scenario, run_id: str, out: Path, opts: ZenohOptions,
                  per_host: int = 0, paused: bool = False) -> int:
    from tether_bus.process import service_setup
    from tether_world.service import serve

    service_setup()
    outcome = serve(scenario, run_id, out, opts, per_host=per_host, paused=paused)
    return 0 if outcome.status == "completed" else 1


def _recorder_target(scenario: Scenario, run_id: str, out: Path, opts: ZenohOptions,
                     viewer: ViewerOptions) -> int:
    from tether_bus.process import service_setup
    from tether_recorder.service import record

    service_setup()
    return record(scenario, run_id, out / "recording.rrd", opts, viewer, out / "logs")


def _host_target(scenario: Scenario, run_id: str, ids: list[str], opts: ZenohOptions,
                 host: str | None = None) -> int:
    from tether_agent.host import run_host
    from tether_bus.process import service_setup

    service_setup()
    run_host(scenario, run_id, ids, opts, host=host)
    return 0


def _drive(session: Any, scenario: Scenario, run_id: str, world: Child,
           children: Children, startup_timeout: float, progress: Progress | None,
           started: float, say: Say, specs: list[ServiceSpec],
           external: Collection[str] = ()) -> tuple[float, Watch]:
    """Wait for every token, start the clock, follow the run until the world exits; the
    start-up time in s, and what was seen of the run."""
    events = session.declare_publisher(keys.events(run_id))
    supervisor = Supervisor(children, specs, scenario, lambda e: events.put(pack(e)))
    with Follower(session, run_id, say) as follower:
        watch = follower.watch
        own = OwnProcesses(world, supervisor, watch, scenario.time.ticks)
        grace = max(STOP_GRACE_S, scenario.lockstep.deadline * 2)
        with follower.interruptible(own, grace):  # Ctrl-C in the wait stops the world too
            expected = {WORLD_TOKEN} | expected_tokens(scenario, specs)
            if children.current(RECORDER) is not None:
                expected.add(RECORDER_TOKEN)
            await_tokens(watch, expected, children, startup_timeout, say,
                         outside={f"agent/{a}" for a in external})
            startup = time.perf_counter() - started
            follower.follow(scenario.time.ticks, progress, side=own, grace=grace)
        _check_router(children)  # the world may have raced to the end without it
        if world.exited() is None:
            raise SimulationError("The world service did not finish the run in time.")
        supervisor.after_run(watch.tick)  # a recorder awaiting its restart starts now
    return startup, watch


@dataclass
class OwnProcesses:
    """`tether run`'s side of the follow (tether_orchestrator.follow.Side): the exit of the
    world's process ends the run; the supervisor keeps the agents (and the recorder)
    going, and gives up with a reason; a ``--secure`` run's router must live."""

    world: Child
    supervisor: Supervisor
    watch: Watch
    ticks: int

    def world_done(self) -> bool:
        return self.world.exited() is not None

    def reason(self) -> str:
        """Once the run is over (:meth:`Watch.over`) the agents' exits are the end of the
        run, not deaths."""
        reason = self.supervisor.poll(self.watch.tick, over=self.watch.over(self.ticks))
        if reason:
            return reason
        _check_router(self.supervisor.children)
        return ""

    def settle(self, timeout: float) -> None:
        self.supervisor.children.wait(self.world, timeout=timeout)


def expected_tokens(scenario: Scenario, specs: list[ServiceSpec]) -> set[str]:
    """The agents' liveliness tokens: one per agent of the scenario, or (per-host wire)
    one per agent host."""
    hosts = {f"host/{s.host}" for s in specs if s.host}
    return hosts or {f"agent/{a}" for a in scenario.agent_ids}


def _check_router(children: Children) -> None:
    """A ``--secure`` run's router carries every message: without it the run is void."""
    router = children.current(ROUTER)
    if router is not None and router.exited() is not None:
        raise SimulationError(router.death_message("during the run")
                              + " Every message went through it; the run cannot go on.")


def _await_recorder(children: Children, viewer: ViewerOptions | None, watch: Watch,
                    say: Say) -> None:
    """Let the recorder log the end of the run and close its file (it exits by itself on
    the world's run_stop); then say what it reported about its viewer, if anything."""
    child = children.current(RECORDER)
    if child is None or viewer is None:
        return
    if RECORDER_TOKEN not in watch.alive | watch.gone:
        return  # it never came alive; await_tokens said so
    code = children.wait(child, timeout=RECORDER_GRACE + viewer.linger)
    if code is None:
        say(f"The recorder was still logging {RECORDER_GRACE + viewer.linger:g} s after the "
            f"run; it is stopped now and its file closed (see {child.log}).")
    elif code != 0:
        say(child.death_message("during the run") + " The recording may be incomplete.")
    _say_restarts(children, child, say)
    for line in _recorder_notes(child):
        say(line)


def _say_restarts(children: Children, last: Child, say: Say) -> None:
    dead = [c for c in children.children if c.name == RECORDER and c is not last]
    if dead:  # their logs were overwritten by the restarted one: no tail to show
        say(f"The recorder process {dead[0].how_it_ended()} during the run; restarted "
            f"{len(dead)} time(s), it wrote the recording again from the world's history.")


def _recorder_notes(child: Child) -> list[str]:
    """The recorder's warnings about its viewer, from its log."""
    try:
        lines = child.log.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return []
    return [x for x in lines if x.startswith("recorder: viewer mode")]


def _ignore(_: str) -> None:
    return None


def _process_fault_counts(path: Path) -> dict[str, int]:
    """Kills, stalls, deaths and restarts, counted from the events the world recorded."""
    counts: dict[str, int] = {}
    for event in read_events(path):
        kind = event.get("kind")
        key = {"fault_injected": str(event.get("fault")), "agent_died": "agent_deaths",
               "agent_restarted": "agent_restarts", "recorder_died": "recorder_deaths",
               "recorder_restarted": "recorder_restarts"}.get(kind or "")
        if key:
            counts[key] = counts.get(key, 0) + 1
    return counts


def _read_outcome(path: Path, world: Child, tick: int, made: dict[str, Any]) -> RunOutcome:
    """The world's metrics.json and ``made`` (:func:`how_made`); if the world died without
    one, say so in the run directory (with ``made`` too)."""
    try:
        metrics = json.loads((path / "metrics.json").read_text(encoding="utf-8"))
        return RunOutcome(metrics["status"], metrics | made)
    except (OSError, json.JSONDecodeError, KeyError):
        reason = world.death_message(f"at tick {tick} without writing metrics.json")
    if (path / LOG_NAME).exists():  # every state up to the crash is in the tick log
        from tether_world.recover import finish_from_log

        finish_from_log(path, reason)  # metrics.json as JSON, numpy scalars converted
        _write_metrics(path, json.loads((path / "metrics.json").read_text("utf-8")) | made)
        raise SimulationError(reason + f" The run directory was finished from {LOG_NAME}.")
    event = {"kind": "run_stop", "tick": tick, "status": "failed", "reason": reason}
    with (path / "events.jsonl").open("a", encoding="utf-8") as f:
        f.write(json.dumps(event, sort_keys=True) + "\n")
    _write_metrics(path, {"status": "failed", "reason": reason, "ticks": tick,
                          "mode": "distributed", **made})
    raise SimulationError(reason)
