"""The bare Zenoh lock-step loop: a run's processes, keys and messages, no computation.

For a scenario, a number of agent processes and a wire mode, the world sends
the scenario's real tick-0 sensor payloads (per agent, or per host), waits for
every answer, and publishes a state payload of the real size; the agent
processes echo a fixed command of the real size; a state subscriber stands in
for the orchestrator (which follows the state) and, optionally, another for
the recorder. Nothing is computed, nothing
integrated: this is the rate the bus itself allows for that traffic, the
yardstick of the distributed run.

Every process is forked from the caller, which never opens a zenoh session.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from tether_bus import keys
from tether_bus.agentwire import sensor_message
from tether_bus.codec import pack
from tether_bus.config import ZenohOptions, fast_publisher, open_session
from tether_bus.hostwire import host_command_message, host_sensor_message
from tether_orchestrator.distributed import agent_groups
from tether_orchestrator.starters import Children, free_port
from tether_schemas.scenario import Scenario
from tether_world.service import host_groups, state_message
from tether_world.simulation import Simulation

Channel = tuple[str, str, bytes]  # sensor key, command key, the command payload


class _Counter:
    """Answers received this tick, counted on zenoh's thread, awaited on ours."""

    def __init__(self) -> None:
        self.got = 0
        self.cond = threading.Condition()

    def hit(self, _sample: Any) -> None:
        with self.cond:
            self.got += 1
            self.cond.notify()

    def reset(self) -> None:
        with self.cond:
            self.got = 0

    def wait(self, n: int) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.got >= n, timeout=10):
                raise RuntimeError(f"only {self.got} of {n} answers within 10 s")


def _process(run: str, ident: str, channels: list[Channel], opts: ZenohOptions) -> int:
    """One agent process (echo on its channels), or, with no channels, a stand-in for the
    orchestrator or the recorder (a state subscriber); then wait for the end."""
    from tether_bus.process import service_setup

    service_setup()
    with open_session(opts) as session:
        subs = []
        for sensor, command, reply in channels:
            pub = fast_publisher(session, command)
            subs.append(session.declare_subscriber(
                sensor, lambda _s, pub=pub, reply=reply: pub.put(reply)))
        if not channels:
            subs.append(session.declare_subscriber(keys.state(run), lambda _s: None))
        token = session.liveliness().declare_token(keys.alive(run, "host", ident))
        done = threading.Event()
        with session.declare_subscriber(keys.control(run), lambda _s: done.set()):
            done.wait()
        token.undeclare()
        for s in subs:
            s.undeclare()
    return 0


def _world(run: str, sends: list[tuple[str, bytes]], answers: str, expect: int, processes: int,
           state: bytes, ticks: int, opts: ZenohOptions, out: Path) -> int:
    with open_session(opts) as session:
        pubs = [(fast_publisher(session, key), payload) for key, payload in sends]
        state_pub = fast_publisher(session, keys.state(run))
        counter = _Counter()
        alive: set[str] = set()
        with (
            session.declare_subscriber(answers, counter.hit),
            session.liveliness().declare_subscriber(
                keys.alive_all(run), lambda s: alive.add(str(s.key_expr)), history=True),
        ):
            end = time.monotonic() + 60
            while len(alive) < processes and time.monotonic() < end:
                time.sleep(0.01)  # start-up only; not part of the measurement
            start = time.perf_counter()
            for _ in range(ticks):
                counter.reset()
                for pub, payload in pubs:
                    pub.put(payload)
                counter.wait(expect)
                state_pub.put(state)
            elapsed = time.perf_counter() - start
        session.put(keys.control(run), b"stop")
    out.write_text(str(ticks / elapsed))
    return 0


def _agent_command() -> bytes:
    return pack({"kind": "command", "tick": 0, "control": [0.0, 0.0], "phi": 0.0})


def agent_message_sizes(scenario: Scenario) -> tuple[int, int]:
    """Bytes of the per-agent wire's largest tick-0 sensor message and of a command: what
    the peers' loops (bench/peers.py) send."""
    sim = Simulation(scenario)
    return max(len(pack(sensor_message(r))) for r in sim.readings()), len(_agent_command())


def bare_rate(scenario: Scenario, per_process: int, wire: str, recorder: bool,
              ticks: int) -> float:
    """Ticks per second of the bare loop with ``scenario``'s traffic: agents in processes
    of ``per_process``, ``wire`` per-agent or per-host, and a state sink if ``recorder``."""
    sim = Simulation(scenario)
    ids = scenario.agent_ids
    run = f"bare-{time.monotonic_ns()}"
    state = pack(state_message(sim) | {"control": sim.pose[:, :2].tolist(),
                                       "phi": [0.0] * sim.n})
    if wire == "per-host":
        batch = sim.read_batch()
        groups = [[(keys.host_sensor(run, h), keys.host_command(run, h),
                    pack(host_command_message(0, batch.agents[lo:hi],
                                              np.zeros((hi - lo, 2)), np.zeros(hi - lo))))]
                  for h, lo, hi in host_groups(ids, per_process)]
        sends = [(keys.host_sensor(run, h), pack(host_sensor_message(batch.rows(lo, hi))))
                 for h, lo, hi in host_groups(ids, per_process)]
        answers, expect = keys.all_host_commands(run), len(groups)
    else:
        reply = _agent_command()
        groups = [[(keys.sensor(run, a), keys.command(run, a), reply) for a in members]
                  for members in agent_groups(ids, per_process)]
        sends = [(keys.sensor(run, a), pack(sensor_message(r)))
                 for a, r in zip(ids, sim.readings(), strict=True)]
        answers, expect = keys.all_commands(run), len(ids)
    groups.append([])  # the orchestrator follows the state
    if recorder:
        groups.append([])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opts = ZenohOptions(connect=(endpoint,))
    tmp = Path(tempfile.mkdtemp())
    children = Children(tmp / "logs")
    try:
        world = children.fork("world", lambda: _world(
            run, sends, answers, expect, len(groups), state, ticks,
            ZenohOptions(listen=(endpoint,)), tmp / "rate"))
        for g, channels in enumerate(groups):
            children.fork(f"p{g}", lambda g=g, c=channels: _process(run, f"p{g}", c, opts))
        if children.wait(world, timeout=900) != 0:
            raise RuntimeError(f"the bare loop's world failed; see {tmp / 'logs'}")
    finally:
        children.stop_all()
    return float((tmp / "rate").read_text())
