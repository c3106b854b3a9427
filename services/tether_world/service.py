"""`tether world`: the world service. Owns the true state and the clock, in lock-step.

The tick sequence is tether_world.lockstep's; the world's part of it is the
bus (:class:`World`): it publishes every agent's reading of state k on its own
sensor key (or one message per agent host), waits on its command inbox for
each agent's command stamped k until the deadline, and publishes every state.
The run directory's data (trajectory.npz, metrics.json, events.jsonl) is
written here, whoever else listens.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_bus import keys
from tether_bus.agentwire import sensor_payload, sensor_payloads
from tether_bus.codec import decode, pack, pack_arrays
from tether_bus.config import ZenohOptions, fast_publisher, open_session
from tether_bus.hostwire import host_sensor_message
from tether_core.errors import WireError
from tether_core.reading import BatchReading, from_readings
from tether_schemas.wire import ControlMsg, CtlMsg, EventMsg
from tether_world.clock import Clock
from tether_world.faults import Readings, TickFaults
from tether_world.history import History
from tether_world.inbox import CommandInbox
from tether_world.lockstep import Answers, LockStep
from tether_world.rundir import RunDirectory
from tether_world.simulation import Event, RunOutcome, Simulation

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


HostGroup = tuple[str, int, int]  # host id, first agent index, end index


def state_message(sim: Simulation) -> dict[str, Any]:
    """State k with the commands that led to it and its metrics row."""
    return {k: v.tolist() if isinstance(v, np.ndarray) else v
            for k, v in _state_fields(sim).items()}


def state_payload(sim: Simulation) -> bytes:
    """``pack(state_message(sim))``, the same bytes, with the arrays packed straight."""
    return pack_arrays(_state_fields(sim))


def _state_fields(sim: Simulation) -> dict[str, Any]:
    rows = sim.series.rows
    metrics = {k: (v[-1] if math.isfinite(v[-1]) else None) for k, v in rows.items()}
    empty = np.zeros(0)
    fields: dict[str, Any] = {
        "kind": "state",
        "tick": sim.tick,
        "t": sim.t,
        "agent_ids": list(sim.agent_ids),
        "pose": sim.pose,
        "control": sim.controls[-1] if sim.controls else empty,
        "phi": sim.phis[-1] if sim.phis else empty,
        "metrics": metrics,
    }
    if sim.links is not None:
        fields["links"] = np.stack(sim.links, axis=1)
    if sim.has_own:  # the plants' own state (velocities), for the viewers
        fields["own_names"] = list(sim.state_names[3:])
        fields["own"] = np.ascontiguousarray(sim.state[:, 3:])
    return fields


class World:
    """The bus side of one run's lock-step on an open zenoh session (a lockstep.Agents):
    readings out, commands in, liveliness and stop requests seen on the way."""

    def __init__(self, session: Any, sim: Simulation, run_id: str, run: RunDirectory,
                 deadline: float, hosts: list[HostGroup] | None = None) -> None:
        self.sim = sim
        self.run_id = run_id
        self.run = run
        self.deadline = deadline
        # --wire per-host: one reading message per host (id, first agent, end) and tick.
        self.hosts = hosts or []
        self.inbox = CommandInbox(run_id, sim.agent_ids,
                                  {h: set(range(lo, hi)) for h, lo, hi in self.hosts},
                                  sim.scenario.network.max_message_bytes)
        self.sensor_pubs = [] if self.hosts else [fast_publisher(session, keys.sensor(run_id, a))
                                                  for a in sim.agent_ids]
        self.host_pubs = [fast_publisher(session, keys.host_sensor(run_id, h))
                          for h, _, _ in self.hosts]
        self.host_agents = {h: list(sim.agent_ids[lo:hi]) for h, lo, hi in self.hosts}
        self.state_pub = fast_publisher(session, keys.state(run_id))
        self.events_pub = fast_publisher(session, keys.events(run_id))
        self._start = threading.Event()
        self.clock = Clock(sim.scenario.time.realtime)
        self.clock.watch_stop(lambda: self.inbox.stop_reason is not None)
        self.phase = "waiting"  # then running, then stopped
        self.stopped_by: str | None = None  # who asked: "operator" (tether ctl) or "orchestrator"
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
            self._stop(msg.reason or "stop requested", "orchestrator")
        self._start.set()  # a stop before the start must wake wait_for_start too

    def _stop(self, reason: str, by: str) -> None:
        if self.inbox.stop_reason is None:
            self.stopped_by = by
        self.inbox.request_stop(reason)
        self.clock.wake()  # a paused run too
        with self._alive_changed:
            self._alive_changed.notify_all()  # and wait_for_agents

    def on_ctl(self, query: Any) -> None:
        """An operator's command (`tether ctl`), acknowledged by a reply."""
        with query:  # leaving it sends the final reply: the querier's get ends
            payload = query.payload
            try:
                msg = decode(b"" if payload is None else payload.to_bytes(), CtlMsg)
            except WireError as exc:
                self.inbox.drop(str(query.key_expr), "malformed")
                query.reply_err(str(exc).encode())
                return
            ok, message = self._control(msg)
            query.reply(keys.ctl(self.run_id), pack(self.ctl_reply(ok, message)))

    def _control(self, msg: CtlMsg) -> tuple[bool, str]:
        if msg.op == "status":
            return True, ""
        if self.phase == "stopped":
            return False, "the run has ended"
        if msg.op == "stop":
            self._stop(msg.reason or "stopped by an operator (tether ctl)", "operator")
            return True, "stopping"
        clock = self.clock
        actions: dict[str, Callable[[], str]] = {
            "pause": clock.pause, "resume": clock.resume, "step": lambda: clock.step(msg.n),
            "rate": lambda: clock.set_rate(msg.factor)}
        done = actions[msg.op]()
        return True, done

    def ctl_reply(self, ok: bool, message: str) -> dict[str, Any]:
        sim = self.sim
        # A run started --paused is paused from the start: its clock will hold at tick 0.
        clocked = self.phase == "running" or (self.phase == "waiting"
                                              and self.clock.state == "paused")
        state = self.clock.state if clocked else self.phase
        with self._alive_changed:
            alive = sorted(self._alive)
        return {"kind": "ctl_reply", "ok": ok, "message": message, "run_id": self.run_id,
                "tick": sim.tick, "t": sim.t, "ticks": sim.ticks, "state": state,
                "rate": self.clock.rate, "alive": alive}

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

    def publish_state(self, sim: Simulation) -> None:
        self.state_pub.put(state_payload(sim))

    # -- lockstep.Agents ------------------------------------------------------------------
    def send(self, readings: Readings, faults: TickFaults) -> None:
        """Open the inbox for the current tick and send every agent its reading.

        Agents the faults cut off get nothing; the inbox neither waits for them nor
        for agents whose command the faults will lose.
        """
        self.inbox.open(self.sim.tick, ignore=faults.no_reading | faults.command_lost)
        if self.hosts:
            self._send_batches(readings, faults)
            return
        if isinstance(readings, BatchReading):
            payloads = sensor_payloads(readings, self.sim.agent_ids)
        else:
            payloads = [sensor_payload(r) for r in readings]
        for k, (payload, pub) in enumerate(zip(payloads, self.sensor_pubs, strict=True)):
            if k not in faults.no_reading:
                pub.put(payload)

    def _send_batches(self, readings: Readings, faults: TickFaults) -> None:
        """Per-host wire: each host gets its agents' readings (those the faults leave)."""
        if isinstance(readings, BatchReading):
            batch = readings
        else:
            batch = from_readings(readings, range(self.sim.n), self.inbox.index)
        for (_, lo, hi), pub in zip(self.hosts, self.host_pubs, strict=True):
            share = batch.rows(lo, hi)
            cut = [k - lo for k in faults.no_reading if lo <= k < hi]
            if cut:
                share = share.without(cut)
            pub.put(pack(host_sensor_message(share)))

    def gather(self, faults: TickFaults) -> Answers:
        return self.inbox.wait_answers(self.deadline)

    def stop_reason(self) -> str | None:
        return self.inbox.stop_reason

    def notes(self, tick: int, t: float) -> list[Event]:
        """agent_lost / agent_alive for the token changes since the last tick, then the
        commands dropped since then."""
        out: list[Event] = []
        while self.liveliness_changes:
            agent, alive = self.liveliness_changes.popleft()
            if tick > 0 or not alive:
                out.append({"tick": tick, "t": t, "agent": agent,
                            "kind": "agent_alive" if alive else "agent_lost"})
        out.extend({"tick": tick, "t": t, "kind": "command_dropped", "key": key,
                    "reason": reason, "count": count}
                   for key, reason, count in self.inbox.take_drops())
        return out

    def dead(self) -> set[int]:
        return self.inbox.dead()

    def failed(self) -> dict[int, tuple[str, str]]:
        return self.inbox.failed()

    def messages(self) -> tuple[dict[int, bytes], dict[int, str]]:
        return self.inbox.messages()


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
    paused: bool = False,
) -> RunOutcome:
    """Run the world service until the last tick, a stop request, or SIGTERM.

    ``per_host`` > 0: the per-host wire mode, with hosts of that many agents. ``paused``:
    start with the clock held at tick 0 (state 0 and its readings published) until an
    operator's resume or step (`tether ctl`).
    """
    import zenoh

    run = RunDirectory.open(out)
    hosts = host_groups(scenario.agent_ids, per_host) if per_host > 0 else None
    sim = Simulation(scenario, history=False)  # its history is the tick log
    with open_session(zenoh_options) as session:
        world = World(session, sim, run_id, run, scenario.lockstep.deadline, hosts)
        if paused:
            world.clock.pause()
        lockstep = LockStep(sim, world, world.emit, run, on_state=world.publish_state,
                            clock=world.clock)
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
            session.declare_queryable(keys.ctl(run_id), world.on_ctl),  # tether ctl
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
                    world.phase = "running"
                    status, reason = lockstep.run()
            except SystemExit:
                status, reason = "terminated", "the world service received SIGTERM"
                raise
            finally:
                world.phase = "stopped"
                outcome = lockstep.finish(status, reason, time.perf_counter() - started,
                                          "distributed", run_id=run_id,
                                          commands_dropped=world.inbox.dropped_total,
                                          **({"stopped_by": world.stopped_by}
                                             if status == "stopped" and world.stopped_by else {}))
                token.undeclare()
    return outcome
