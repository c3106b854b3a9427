"""The distributed run: world and agents as processes on Zenoh, started and stopped here.

1. Write the run directory's scenario.json; choose a run id and a loopback port.
2. Start the recorder if asked (it writes DIR/recording.rrd), the world
   (listening on the port), then the agents (connecting to it; one per process,
   or hosts of ``agents_per_process``).
3. Wait for every liveliness token until the start-up deadline; name the ones
   that never came. Outside agents (``external``: agents this run does not start, such
   as robots or programs in other languages, docs/agents.md) are waited for like the
   others, after the orchestrator has said what they need (tether_orchestrator.runid).
4. Tell the world to start; follow its state for progress and its events for the
   end of the run (see :meth:`Watch.over`).
5. On the last tick, Ctrl-C or the death of the world or an agent: make the world
   finish the run directory (stop with a reason), give the recorder time to log
   the end, then stop every process; add to metrics.json how the run was made.

The recorder never holds the run back: its death is not a reason to stop, and
the world does not wait for it (it is only a subscriber); the supervisor
restarts it, and it catches up from the world's history.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tether_bus import keys
from tether_bus.codec import decode, pack, tick_of_state
from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import SimulationError, WireError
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
from tether_schemas.wire import EventMsg
from tether_world.rundir import RunDirectory
from tether_world.service import host_groups
from tether_world.simulation import RunOutcome
from tether_world.ticklog import LOG_NAME

if TYPE_CHECKING:
    from tether_recorder.options import ViewerOptions
    from tether_schemas.scenario import Scenario

# progress(tick, ticks, note): note is "paused" while an operator holds the clock.
Progress = Callable[[int, int, str], None]
Say = Callable[[str], None]
# After the world has finished: how long the recorder may take to log the rest.
RECORDER_GRACE = 60.0


@dataclass
class Watch:
    """What the orchestrator learns from the bus: who is alive, how far the world got."""

    run_id: str
    alive: set[str] = field(default_factory=set)
    gone: set[str] = field(default_factory=set)
    tick: int = 0
    changed: threading.Event = field(default_factory=threading.Event)
    stop: dict[str, Any] | None = None  # the world's run_stop event, once it came
    paused: bool = False  # an operator holds the clock (tether ctl)

    def on_token(self, sample: Any) -> None:
        import zenoh

        parsed = keys.parse_alive(self.run_id, str(sample.key_expr))
        if parsed is None:
            return
        name = f"{parsed[0]}/{parsed[1]}"
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(name)
        else:
            self.alive.discard(name)
            self.gone.add(name)
        self.changed.set()

    def on_state(self, sample: Any) -> None:
        tick = tick_of_state(sample.payload.to_bytes())  # the tick only: no pose validated
        if tick is None:
            return
        self.tick = tick
        self.changed.set()

    def on_event(self, sample: Any) -> None:
        """Of the events, the world's run_stop (the end of the run) and an operator's pause
        and resume (for the progress bar) matter here."""
        try:
            event = decode(sample.payload.to_bytes(), EventMsg)
        except WireError:
            return
        if event.kind in ("paused", "resumed", "stepped"):
            self.paused = event.kind == "paused"
            self.changed.set()
        if event.kind == "run_stop":
            self.stop = event.model_dump()
            self.changed.set()

    def over(self, ticks: int) -> bool:
        """Has the world ended the run (of ``ticks`` ticks)?

        Yes once it has published the state of the last tick (it awaits no command after
        it) or its run_stop (which also ends a run stopped early). Agent processes exit by
        themselves on run_stop, so from then on an agent process that ends has not died:
        the supervisor reports no death and restarts nothing. The last state leaves the
        world before run_stop, so it is normally seen before any agent has exited; an
        agent that is still quicker than us exits with 0, which the supervisor does not
        take for a death either (tether_orchestrator.supervisor).
        """
        return self.stop is not None or self.tick >= ticks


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
    watch = Watch(run_id)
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
            startup = _drive(session, scenario, run_id, watch, world, children,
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


def _drive(session: Any, scenario: Scenario, run_id: str, watch: Watch, world: Child,
           children: Children, startup_timeout: float, progress: Progress | None,
           started: float, say: Say, specs: list[ServiceSpec],
           external: Collection[str] = ()) -> float:
    """Wait for every token, start the clock, follow the run; the start-up time in s."""
    control = session.declare_publisher(keys.control(run_id))
    events = session.declare_publisher(keys.events(run_id))
    supervisor = Supervisor(children, specs, scenario, lambda e: events.put(pack(e)))
    with (
        session.liveliness().declare_subscriber(keys.alive_all(run_id), watch.on_token,
                                                history=True),
        session.declare_subscriber(keys.state(run_id), watch.on_state),
        session.declare_subscriber(keys.events(run_id), watch.on_event),
    ):
        try:
            expected = {"world/world"} | expected_tokens(scenario, specs)
            if children.current(RECORDER) is not None:
                expected.add("recorder/recorder")
            await_tokens(watch, expected, children, startup_timeout, say,
                         outside={f"agent/{a}" for a in external})
            startup = time.perf_counter() - started
            control.put(pack({"kind": "start", "reason": ""}))
            reason = _follow(watch, world, supervisor, scenario.time.ticks, progress)
            if reason:
                control.put(pack({"kind": "stop", "reason": reason}))
            if children.wait(world, timeout=max(10.0, scenario.lockstep.deadline * 2)) is None:
                raise SimulationError("The world service did not finish the run in time.")
            supervisor.after_run(watch.tick)  # a recorder awaiting its restart starts now
        except KeyboardInterrupt:
            control.put(pack({"kind": "stop", "reason": "interrupted (Ctrl-C)"}))
            children.wait(world, timeout=10.0)
            raise
    return startup


def expected_tokens(scenario: Scenario, specs: list[ServiceSpec]) -> set[str]:
    """The agents' liveliness tokens: one per agent of the scenario, or (per-host wire)
    one per agent host."""
    hosts = {f"host/{s.host}" for s in specs if s.host}
    return hosts or {f"agent/{a}" for a in scenario.agent_ids}


def await_tokens(watch: Watch, expected: set[str], children: Children, timeout: float,
                  say: Say | None = None, outside: Collection[str] = ()) -> None:
    """Until every ``role/id`` of ``expected`` is alive; SimulationError naming the missing
    ones at ``timeout``, or at once if a child died. ``outside``: the tokens of outside
    agents, which nobody here starts: named apart ("outside agent(s) ... never joined")."""
    end = time.monotonic() + timeout
    while not expected <= watch.alive:
        dead = children.dead()
        recorder = next((c for c in dead if c.name == RECORDER), None)
        if recorder is not None and "recorder/recorder" in expected:
            expected.discard("recorder/recorder")  # the run goes on without a recording
            (say or _ignore)(recorder.death_message("before the run started")
                             + " The run goes on without a recording.")
        dead = [c for c in dead if c.name != RECORDER]
        if dead:
            raise SimulationError(dead[0].death_message("before the run started"))
        left = end - time.monotonic()
        if left <= 0:
            raise SimulationError(_never_came(expected - watch.alive, set(outside), timeout,
                                              watch.run_id))
        watch.changed.clear()
        watch.changed.wait(min(left, 0.2))


def _never_came(missing: set[str], outside: set[str], timeout: float, run_id: str) -> str:
    """The start-up timeout's message: the outside agents that never joined, then the
    services of the run that never came alive (at most 20 names each)."""

    def names(tokens: list[str]) -> str:
        listed = ", ".join(m.split("/", 1)[1] for m in tokens[:20])
        return listed + (f" and {len(tokens) - 20} more" if len(tokens) > 20 else "")

    theirs, ours = sorted(missing & outside), sorted(missing - outside)
    parts = []
    if theirs:
        parts.append(f"outside agent(s) {names(theirs)} never joined within {timeout:g} s "
                     f"(run id {run_id}; what they need was printed before the wait, "
                     "docs/agents.md).")
    if ours:
        parts.append(f"{len(ours)} service(s) never came alive within {timeout:g} s: "
                     f"{names(ours)}.")
    return " ".join(parts)


def _follow(watch: Watch, world: Child, supervisor: Supervisor, ticks: int,
            progress: Progress | None) -> str:
    """Until the world exits: progress, process faults and restarts; a reason to stop if
    an agent process cannot be kept alive. Once the run is over (:meth:`Watch.over`) the
    agents' exits are the end of the run, not deaths."""
    while world.exited() is None:
        if progress is not None:
            progress(watch.tick, ticks, "paused" if watch.paused else "")
        reason = supervisor.poll(watch.tick, over=watch.over(ticks))
        if reason:
            return reason
        _check_router(supervisor.children)
        watch.changed.clear()
        watch.changed.wait(0.05)
    _check_router(supervisor.children)  # the world may have raced to the end without it
    if progress is not None:
        progress(watch.tick, ticks, "")
    return ""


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
    if "recorder/recorder" not in watch.alive | watch.gone:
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
    with (path / "events.jsonl").open(encoding="utf-8") as f:
        for line in f:
            event = json.loads(line)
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
