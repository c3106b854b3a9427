"""`tether agent` and `tether agents`: run controllers against the world over Zenoh.

Each hosted agent subscribes only to its own sensor key and publishes only on
its own command key, with its own controller (and its own state). A host with
one agent is exactly `tether agent`. Each reading is answered in its
subscriber's callback: zenoh runs every callback subscriber on its own thread,
one sample after another, so an agent's readings are handled in order and no
hand-off to another thread sits on the lock-step's critical path. The main
thread only waits for the end of the run (or a signal).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_agent.team import Team
from tether_bus import keys
from tether_bus.agentwire import command_payload, no_command_message, reading_of
from tether_bus.codec import decode, pack
from tether_bus.config import ZenohOptions, fast_publisher, open_session
from tether_bus.hostwire import batch_from, host_command_message
from tether_core.controllers import Command
from tether_core.errors import WireError
from tether_schemas.wire import EventMsg, HostSensorMsg

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

# How often the main thread looks up from its wait, so that Ctrl-C and SIGTERM
# are handled promptly.
_POLL_S = 0.2


class HostedAgent:
    """One agent: its controller (in its team) and its command publisher."""

    def __init__(self, ident: str, index: int, team: Team, publisher: Any) -> None:
        self.ident = ident
        self.index = index
        self.team = team
        self.publisher = publisher
        self.last_tick = -1

    def on_sensor(self, sample: Any) -> None:
        """A reading on our own sensor key (zenoh's thread): answer it."""
        try:
            reading = reading_of(sample.payload.to_bytes())
        except WireError:
            return  # garbage on our own sensor key: ignore it, keep going
        if reading.tick <= self.last_tick:
            # The world's ticks only increase: this is a replay, and stepping on it would
            # overwrite the controller's memory of the previous tick.
            return
        self.last_tick = reading.tick
        got = self.team.answer_one(self.index, reading)
        if isinstance(got, Command):
            self.publisher.put(command_payload(got))
        else:  # say so: the world applies the miss policy now, not at the deadline
            self.publisher.put(pack(no_command_message(reading.tick, *got)))


class BatchedHost:
    """``--wire per-host``: all of a host's agents' readings in one message, one answer.

    Each agent's controller works on its own rows of the batch (tether_agent.team).
    """

    def __init__(self, scenario: Scenario, agent_ids: list[str], publisher: Any) -> None:
        index = {a: k for k, a in enumerate(scenario.agent_ids)}
        self.agents = sorted(index[a] for a in agent_ids)
        self.mine = set(self.agents)
        self.n_agents = len(index)
        self.team = Team(scenario, self.agents)
        self.publisher = publisher
        self.last_tick = -1

    def on_sensor(self, sample: Any) -> None:
        try:
            batch = batch_from(decode(sample.payload.to_bytes(), HostSensorMsg), self.n_agents)
        except WireError:
            return
        if not set(batch.agents.tolist()) <= self.mine:
            return  # not our agents: never compute for anybody else
        if batch.tick <= self.last_tick:
            return  # a replay (see HostedAgent.on_sensor)
        self.last_tick = batch.tick
        replies = self.team.answer(batch)
        failed = [(k, why, error) for k, (why, error) in sorted(replies.failed.items())]
        if isinstance(replies.commands, tuple):
            agents, (control, phi) = batch.agents, replies.commands
        else:
            rows = sorted(replies.commands)
            agents = np.array(rows, dtype=np.intp)
            control = np.array([replies.commands[k].control for k in rows],
                               dtype=np.float64).reshape(-1, 2)
            phi = np.array([replies.commands[k].phi for k in rows], dtype=np.float64)
        messages, errors = replies.mail()
        self.publisher.put(pack(host_command_message(batch.tick, agents, control, phi, failed,
                                                     messages, errors)))


def run_host(
    scenario: Scenario,
    run_id: str,
    agent_ids: list[str],
    zenoh_options: ZenohOptions,
    on_ready: Callable[[], None] | None = None,
    host: str | None = None,
) -> None:
    """Serve ``agent_ids`` until the run stops (run_stop event) or the process is told to end.

    ``host``: the per-host wire mode, on that host's keys.
    """

    unknown = [a for a in agent_ids if a not in scenario.agent_ids]
    if unknown:
        raise ValueError(f"agents {', '.join(unknown)} are not in scenario {scenario.name}")
    done = threading.Event()

    def on_event(sample: Any) -> None:
        try:
            if decode(sample.payload.to_bytes(), EventMsg).kind == "run_stop":
                done.set()
        except WireError:
            pass

    with open_session(zenoh_options) as session:
        if host is not None:
            batched = BatchedHost(scenario, agent_ids,
                                  fast_publisher(session, keys.host_command(run_id, host)))
            subscribers = [session.declare_subscriber(keys.host_sensor(run_id, host),
                                                      batched.on_sensor)]
        else:
            index = {a: k for k, a in enumerate(scenario.agent_ids)}
            team = Team(scenario, sorted(index[a] for a in agent_ids))
            agents = [HostedAgent(a, index[a], team,
                                  fast_publisher(session, keys.command(run_id, a)))
                      for a in agent_ids]
            subscribers = [session.declare_subscriber(keys.sensor(run_id, agent.ident),
                                                      agent.on_sensor) for agent in agents]
        events = session.declare_subscriber(keys.events(run_id), on_event)
        # Tokens last: whoever sees an agent's token knows its subscriber is in place.
        # One token a host in the per-host wire mode (10,000 agents' tokens take longer to
        # spread than a run takes to start); the world knows which agents a host holds.
        alive = ([keys.alive(run_id, "host", host)] if host is not None else
                 [keys.alive(run_id, "agent", a) for a in agent_ids])
        tokens = [session.liveliness().declare_token(k) for k in alive]
        if on_ready is not None:
            on_ready()
        try:
            while not done.wait(_POLL_S):
                pass
        finally:
            for token in tokens:
                token.undeclare()
            for sub in [*subscribers, events]:
                sub.undeclare()
