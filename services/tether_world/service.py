"""`tether world`: the world service. Owns the true state and the clock, in lock-step.

Tick k: publish every agent's reading of state k on its own sensor key; wait
for each agent's command stamped k until the deadline; apply the scenario's
miss policy (hold, zero or abort) to those that missed it, recording an event;
integrate with the commands in agent order; publish state k+1. The run
directory's data (trajectory.npz, metrics.json, events.jsonl) is written here,
whoever else listens.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_bus import keys
from tether_bus.codec import WireError, decode, pack, sensor_message
from tether_bus.config import ZenohOptions, fast_publisher, open_session
from tether_bus.fastpath import sensor_payloads
from tether_bus.hostwire import host_sensor_message
from tether_core.batch import from_readings
from tether_schemas.wire import ControlMsg, EventMsg
from tether_world.faults import FaultPlan, TickFaults, assemble, miss_event
from tether_world.history import History
from tether_world.inbox import CommandInbox
from tether_world.rundir import RunDirectory
from tether_world.simulation import Event, RunOutcome, Simulation, finish_metrics

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


HostGroup = tuple[str, int, int]  # host id, first agent index, end index


def state_message(sim: Simulation) -> dict[str, Any]:
    """State k with the commands that led to it and its metrics row."""
    rows = sim.series.rows
    metrics = {k: (v[-1] if math.isfinite(v[-1]) else None) for k, v in rows.items()}
    return {
        "kind": "state",
        "tick": sim.tick,
        "t": sim.t,
        "agent_ids": list(sim.agent_ids),
        "pose": sim.pose.tolist(),
        "control": sim.controls[-1].tolist() if sim.controls else [],
        "phi": sim.phis[-1].tolist() if sim.phis else [],
        "metrics": metrics,
    }


class World:
    """One run of the world service on an open zenoh session."""

    def __init__(self, session: Any, scenario: Scenario, run_id: str, run: RunDirectory,
                 hosts: list[HostGroup] | None = None) -> None:

        self.scenario = scenario
        self.run_id = run_id
        self.run = run
        self.sim = Simulation(scenario, history=False)  # its history is the tick log
        # --wire per-host: one reading message per host (id, first agent, end) and tick.
        self.hosts = hosts or []
        self.inbox = CommandInbox(run_id, self.sim.agent_ids,
                                  {h: set(range(lo, hi)) for h, lo, hi in self.hosts})
        self.plan = FaultPlan(scenario)
        self.tick_faults = TickFaults()
        self.missed = 0
        self.last = np.zeros((self.sim.n, 2))  # the "hold" policy's memory
        self.sensor_pubs = [] if self.hosts else [fast_publisher(session, keys.sensor(run_id, a))
                                                  for a in self.sim.agent_ids]
        self.host_pubs = [fast_publisher(session, keys.host_sensor(run_id, h))
                          for h, _, _ in self.hosts]
        self.host_agents = {h: list(self.sim.agent_ids[lo:hi]) for h, lo, hi in self.hosts}
        self.state_pub = fast_publisher(session, keys.state(run_id))
        self.events_pub = fast_publisher(session, keys.events(run_id))
        self._start = threading.Event()
        self._alive: set[str] = set()
        # (agent, alive) since the last tick, drained into events; appended on zenoh's threads
        self.liveliness_changes: collections.deque[tuple[str, bool]] = collections.deque()
        self._alive_changed = threading.Condition()

    # -- bus callbacks (zenoh threads) -------------------------------------------------
    def on_command(self, sample: Any) -> None:
        self.inbox.offer(str(sample.key_expr), sample.payload.to_bytes())

    def on_host_command(self, sample: Any) -> None:
        self.inbox.offer_host(str(sample.key_expr), sample.payload.to_bytes())

    def on_control(self, sample: Any) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), ControlMsg)
        except WireError:
            self.inbox.drop(str(sample.key_expr), "malformed")
            return
        if msg.kind == "stop":
            self.inbox.request_stop(msg.reason or "stop requested")
            with self._alive_changed:
                self._alive_changed.notify_all()  # and wait_for_agents
        self._start.set()  # a stop before the start must wake wait_for_start too

    def on_token(self, sample: Any) -> None:
        """Agents' liveliness, seen on the world's own links to them."""
        import zenoh

        parsed = keys.parse_alive(self.run_id, str(sample.key_expr))
        if parsed is None:
            return
        role, ident = parsed
        if role == "agent" and ident in self.inbox.index:
            agents = [ident]
        elif role == "host" and ident in self.host_agents:  # per-host wire: one token a host
            agents = self.host_agents[ident]
        else:
            return  # (a token of a peer that is not an agent of the run is not an event)
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._alive_changed:
            (self._alive.update if alive else self._alive.difference_update)(agents)
            self._alive_changed.notify_all()
        # The lock-step stops waiting for a dead agent at once (within the tick), and
        # waits for it again from the tick after its token is back.
        for agent in agents:
            self.inbox.set_alive(agent, alive)
            self.liveliness_changes.append((agent, alive))

    def wait_for_agents(self, timeout: float) -> bool:
        """Until every agent's token is seen here: their sensor subscribers reached us first."""
        wanted = set(self.sim.agent_ids)
        with self._alive_changed:
            self._alive_changed.wait_for(
                lambda: wanted <= self._alive or self.inbox.stop_reason is not None, timeout)
            return wanted <= self._alive and self.inbox.stop_reason is None

    def on_remote_event(self, sample: Any) -> None:
        """Events from the orchestrator (or others) go into events.jsonl too."""
        try:
            event = decode(sample.payload.to_bytes(), EventMsg)
        except WireError:
            self.inbox.drop(str(sample.key_expr), "malformed")
            return
        self.run.event(event.model_dump())

    # -- the run ----------------------------------------------------------------------
    def emit(self, event: Event) -> None:
        self.run.event(event)
        self.events_pub.put(pack(event))

    def wait_for_start(self, timeout: float) -> bool:
        """Until the orchestrator says start (True), or stop, or the timeout (False)."""
        return self._start.wait(timeout) and self.inbox.stop_reason is None

    def _report_liveliness(self) -> None:
        """agent_lost / agent_alive events for the token changes since the last tick."""
        while self.liveliness_changes:
            agent, alive = self.liveliness_changes.popleft()
            if self.sim.tick > 0 or not alive:
                self.emit({"tick": self.sim.tick, "t": self.sim.t, "agent": agent,
                           "kind": "agent_alive" if alive else "agent_lost"})

    def publish_readings(self) -> None:
        """Open the inbox for the current tick and send every agent its reading.

        Agents the faults cut off get nothing; the inbox neither waits for them nor
        for agents whose command the faults will lose.
        """
        sim = self.sim
        self.tick_faults = self.plan.at(sim.tick)
        tf = self.tick_faults
        for event in tf.events:
            self.emit(event)
        self.inbox.open(sim.tick, ignore=tf.no_reading | tf.command_lost)
        if self.hosts:
            self._publish_batches(tf)
            return
        if self.plan.transparent:
            payloads = sensor_payloads(sim.read_batch(), sim.agent_ids)
        else:
            payloads = [pack(sensor_message(r)) for r in self.plan.readings(sim.readings(), tf)]
        for k, (payload, pub) in enumerate(zip(payloads, self.sensor_pubs, strict=True)):
            if k not in tf.no_reading:
                pub.put(payload)

    def _publish_batches(self, tf: TickFaults) -> None:
        """Per-host wire: each host gets its agents' readings (those the faults leave)."""
        sim = self.sim
        if self.plan.transparent:
            batch = sim.read_batch()
        else:
            batch = from_readings(self.plan.readings(sim.readings(), tf), range(sim.n),
                                  self.inbox.index)
        for (_, lo, hi), pub in zip(self.hosts, self.host_pubs, strict=True):
            share = batch.rows(lo, hi)
            cut = [k - lo for k in tf.no_reading if lo <= k < hi]
            if cut:
                share = share.without(cut)
            pub.put(pack(host_sensor_message(share)))

    def step(self, deadline: float, policy: str) -> str | None:
        """One tick (its readings are out already); returns a reason to stop, or None."""
        sim = self.sim
        got = self.inbox.wait(deadline)
        if self.inbox.stop_reason:
            return self.inbox.stop_reason
        self._report_liveliness()
        assembled = assemble(sim.n, got, self.last, policy)
        for key, reason, count in self.inbox.take_drops():
            self.emit({"tick": sim.tick, "t": sim.t, "kind": "command_dropped", "key": key,
                       "reason": reason, "count": count})
        if assembled is None:
            late = [a for k, a in enumerate(sim.agent_ids) if k not in got]
            return (f"the commands of {', '.join(late[:10])} did not come and the miss "
                    "policy is abort")
        control, phi, missing = assembled
        dead = self.inbox.dead() if missing else set()
        for k in missing:
            event = miss_event(sim, k, self.tick_faults, policy)
            if k in dead and event["cause"] == "deadline":
                event.update(kind="command_lost", cause="agent_dead")
            self.emit(event)
            self.missed += event["kind"] == "deadline_missed"
        self.last = control
        sim.advance(control, phi)
        if not sim.done:
            self.publish_readings()  # the agents work on k+1 while we measure it
        for event in sim.measure():
            self.emit(event)
        self.run.log_state(sim)
        self.state_pub.put(pack(state_message(sim)))
        return None

def host_groups(agent_ids: tuple[str, ...], per_host: int) -> list[HostGroup]:
    """The agent hosts of ``--wire per-host``: ``h0``, ``h1``, ... with ``per_host``
    consecutive agents each (the orchestrator starts its hosts from the same rule)."""
    n = len(agent_ids)
    return [(f"h{g}", lo, min(lo + per_host, n)) for g, lo in enumerate(range(0, n, per_host))]


def serve(
    scenario: Scenario,
    run_id: str,
    out: Path,
    zenoh_options: ZenohOptions,
    start_timeout: float = 600.0,
    per_host: int = 0,
) -> RunOutcome:
    """Run the world service until the last tick, a stop request, or SIGTERM.

    ``per_host`` > 0: the per-host wire mode, with hosts of that many agents.
    """
    import zenoh

    lock = scenario.lockstep
    run = RunDirectory.open(out)
    hosts = host_groups(scenario.agent_ids, per_host) if per_host > 0 else None
    with open_session(zenoh_options) as session:
        world = World(session, scenario, run_id, run, hosts)
        remote = zenoh.Locality.REMOTE
        with (
            session.declare_subscriber(keys.all_commands(run_id), world.on_command),
            session.declare_subscriber(keys.all_host_commands(run_id), world.on_host_command),
            session.declare_subscriber(keys.control(run_id), world.on_control),
            session.declare_subscriber(keys.events(run_id), world.on_remote_event,
                                       allowed_origin=remote),
            session.liveliness().declare_subscriber(keys.alive_all(run_id), world.on_token,
                                                    history=True),
            session.declare_queryable(keys.history(run_id),  # for late and restarted recorders
                                      History(out, keys.history(run_id)).on_query),
        ):
            # Declared last: whoever sees this token knows our subscribers are in place.
            token = session.liveliness().declare_token(keys.alive(run_id, "world", "world"))
            status, reason = "completed", ""
            started = time.perf_counter()
            try:
                if not world.wait_for_start(start_timeout):
                    status, reason = "stopped", world.inbox.stop_reason or "never started"
                elif not world.wait_for_agents(start_timeout):
                    status, reason = "stopped", (world.inbox.stop_reason
                                                 or "not every agent's token reached the world")
                else:
                    started = time.perf_counter()
                    world.emit({"tick": 0, "t": 0.0, "kind": "run_start", "mode": "distributed",
                                "run_id": run_id})
                    world.state_pub.put(pack(state_message(world.sim)))
                    world.run.log_state(world.sim)
                    world.publish_readings()
                    status, reason = _loop(world, scenario, lock.deadline, lock.on_miss)
            except SystemExit:
                status, reason = "terminated", "the world service received SIGTERM"
                raise
            finally:
                outcome = _finish(world, status, reason, time.perf_counter() - started)
                token.undeclare()
    return outcome


def _loop(world: World, scenario: Scenario, deadline: float, policy: str) -> tuple[str, str]:
    sim = world.sim
    realtime = scenario.time.realtime
    wall0 = time.perf_counter()
    while not sim.done:
        reason = world.step(deadline, policy)
        if reason:
            return ("aborted" if "abort" in reason else "stopped"), reason
        if realtime > 0:
            ahead = wall0 + sim.tick * sim.dt / realtime - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)  # pacing, not synchronisation
    return "completed", ""


def _finish(world: World, status: str, reason: str, wall: float) -> RunOutcome:
    sim = world.sim
    metrics = finish_metrics(sim, wall, status, mode="distributed")
    metrics.update(missed_deadlines=world.missed, commands_dropped=world.inbox.dropped_total,
                   run_id=world.run_id, stop_reason=reason, faults=world.plan.counts)
    # The metrics ride along, so that an orchestrator on another machine (--attach) can
    # report the run without reading the world's run directory.
    stop = {"tick": sim.tick, "t": sim.t, "kind": "run_stop", "status": status, "reason": reason,
            "metrics": metrics}
    world.run.write_results(sim, metrics)
    world.emit(stop)
    world.run.close()
    return RunOutcome(status, metrics)
