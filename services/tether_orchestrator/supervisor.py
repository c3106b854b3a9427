"""Keeps a distributed run's agent processes going: injects the process faults of the
scenario (kill_agent, stall_agent) and restarts agent processes that die; restarts the
recorder too.

A dead agent process is restarted after a back-off (0.5, 1, 2 s), at most
``MAX_RESTARTS`` times per process; past that the run stops with the reason.
A restarted agent starts without its old state (for rendezvous, without its
theta_d memory) and rejoins at the tick after its liveliness token is back
(the world stops waiting for it as soon as its token goes). Every fault and
restart is an event on the run's events key, which the world records.

Once the run is over (the orchestrator saw the last tick's state or the world's
run_stop) every agent process ends by itself: an exit is then no death, no
``agent_died`` is published (only bus subscribers would see it: the world has
closed events.jsonl), nothing is restarted, not even a restart still due from
a death before the end, and no fault is injected any more.

A recorder that dies (any exit but 0, done, or 2, bad input) is restarted with
the same back-off and bound, never a reason to stop: the world does not wait
for it, and the restarted recorder writes the whole recording again from the
world's history (tether_recorder.catchup). Events ``recorder_died`` and
``recorder_restarted``.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from tether_orchestrator.starters import RECORDER, Child, Children, ServiceSpec
from tether_schemas.faults import KillAgent, StallAgent

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

MAX_RESTARTS = 3
EXIT_BAD_INPUT = 2  # a recorder that exits so would do it again
BACKOFF_S = (0.5, 1.0, 2.0)
Emit = Callable[[dict[str, Any]], None]


class Supervisor:
    """Called from the orchestrator's follow loop; returns a reason to stop, or None."""

    def __init__(self, children: Children, specs: list[ServiceSpec], scenario: Scenario,
                 emit: Emit) -> None:
        self.children = children
        self.specs = {s.name: s for s in specs if s.agents}
        self.host_of = {a: s.name for s in specs for a in s.agents}
        self.dt = scenario.time.dt
        # Stamped when we act, not when the world records it: fault timings start here.
        self.emit: Emit = lambda event: emit({"wall": time.time(), **event})
        self.kills = sorted((f for f in scenario.faults if isinstance(f, KillAgent)),
                            key=lambda f: f.at)
        self.stalls = sorted((f for f in scenario.faults if isinstance(f, StallAgent)),
                             key=lambda f: f.at)
        self.resume: list[tuple[float, Child, str]] = []
        self.pending: dict[str, float] = {}
        self.restarts: Counter[str] = Counter()
        self.handled: set[int] = set()
        self.recorder = next((s for s in specs if s.name == RECORDER), None)
        self.recorder_due: float | None = None
        self.recorder_restarts = 0

    def poll(self, tick: int, over: bool = False) -> str | None:
        """``over``: the run is over (tether_orchestrator.distributed.Watch.over)."""
        now = time.monotonic()
        if not over:
            self._inject(tick, now)
        self._resume_stalled(tick, now)
        self._keep_recorder(tick, now)
        if over:
            self._let_agents_end()
            return None
        return self._restart_dead(tick, now)

    def _inject(self, tick: int, now: float) -> None:
        """The scenario's kill_agent and stall_agent faults that are due."""
        t = tick * self.dt
        while self.kills and self.kills[0].at <= t:
            kill = self.kills.pop(0)
            self._signal(kill.agent, signal.SIGKILL, tick, {"fault": "kill_agent"})
        while self.stalls and self.stalls[0].at <= t:
            stall = self.stalls.pop(0)
            child = self._signal(stall.agent, signal.SIGSTOP, tick, {"fault": "stall_agent",
                                                                    "duration": stall.duration})
            if child is not None:
                self.resume.append((now + stall.duration, child, stall.agent))

    def _resume_stalled(self, tick: int, now: float) -> None:
        """SIGCONT the stalled agent processes whose stall is over (after the end of the run
        too: a stopped process could not exit)."""
        for due, child, agent in [r for r in self.resume if r[0] <= now]:
            self.resume.remove((due, child, agent))
            if child.exited() is None:
                os.kill(child.process.pid, signal.SIGCONT)
            self.emit({"kind": "fault_end", "tick": tick, "t": tick * self.dt, "agent": agent,
                       "fault": "stall_agent"})

    def _keep_recorder(self, tick: int, now: float) -> None:
        spec = self.recorder
        child = None if spec is None else self.children.current(spec.name)
        if spec is None or child is None:
            return
        code = child.exited()
        if code not in (None, 0, EXIT_BAD_INPUT) and id(child) not in self.handled:
            self.handled.add(id(child))
            restart = self.recorder_restarts < MAX_RESTARTS
            if restart:
                self.recorder_due = now + BACKOFF_S[self.recorder_restarts]
            self.emit({"kind": "recorder_died", "tick": tick, "t": tick * self.dt,
                       "process": spec.name, "exit_code": code, "restart": restart})
        if self.recorder_due is not None and self.recorder_due <= now:
            self.recorder_due = None
            self.recorder_restarts += 1
            self.children.spawn(spec.name, spec.argv)
            self.emit({"kind": "recorder_restarted", "tick": tick, "t": tick * self.dt,
                       "process": spec.name, "attempt": self.recorder_restarts})

    def after_run(self, tick: int) -> None:
        """The world has finished: a recorder that died, or waits for its restart, starts at
        once (it records the finished run directory; the world records no more events)."""
        self._keep_recorder(tick, math.inf)

    def _signal(self, agent: str, sig: int, tick: int, what: dict[str, Any]) -> Child | None:
        child = self.children.current(self.host_of[agent])
        if child is None or child.exited() is not None:
            return None
        os.kill(child.process.pid, sig)
        self.emit({"kind": "fault_injected", "tick": tick, "t": tick * self.dt, "agent": agent,
                   "process": child.name, **what})
        return child

    def _let_agents_end(self) -> None:
        """The run is over: agent processes that end now have finished, and a restart
        still due would start an agent for a run that has no tick left."""
        self.pending.clear()
        self.handled.update(id(c) for c in self.children.dead() if c.name in self.specs)

    def _restart_dead(self, tick: int, now: float) -> str | None:
        for child in self.children.dead():
            if child.name not in self.specs or id(child) in self.handled:
                continue
            self.handled.add(id(child))
            if child.exited() == 0:
                # An agent process exits 0 only on the world's run_stop (run_host returns
                # only then; SIGTERM is 143, a crash 1, a signal < 0). So the run is over,
                # and the agent heard of it before we did.
                continue
            if self.restarts[child.name] >= MAX_RESTARTS:
                return (f"The {child.name} process died at tick {tick} after "
                        f"{MAX_RESTARTS} restarts (exit {child.exited()}); giving up.")
            self.pending[child.name] = now + BACKOFF_S[self.restarts[child.name]]
            self.emit({"kind": "agent_died", "tick": tick, "t": tick * self.dt,
                       "process": child.name, "exit_code": child.exited(),
                       "agents": list(self.specs[child.name].agents)})
        for name, due in list(self.pending.items()):
            if due <= now:
                del self.pending[name]
                self.restarts[name] += 1
                self.children.spawn(name, self.specs[name].argv)
                self.emit({"kind": "agent_restarted", "tick": tick, "t": tick * self.dt,
                           "process": name, "attempt": self.restarts[name],
                           "agents": list(self.specs[name].agents)})
        return None

    def counts(self) -> dict[str, int]:
        return {"restarts": sum(self.restarts.values())}
