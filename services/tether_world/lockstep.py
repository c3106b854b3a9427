"""The lock-step loop (DESIGN.md, "Lock-step time"), written once for both modes.

Tick k: the fault plan of tick k (its events); every agent's reading of state k,
less what the faults take away, with the neighbour messages of tick k-1; the agents'
commands for tick k, gathered, and their messages routed (tether_world.network);
assembled in agent order with the miss policy for the missing (and an event
each); the integration to state k+1; state k+1's readings handed out at once
(so that distributed agents compute while the world measures); state k+1
measured (edge events) and logged; then real-time pacing.

The one thing the modes do differently is how commands are gathered, an
:class:`Agents`: the in-process runner calls every agent's controller itself
(tether_orchestrator.inprocess), the world service publishes the readings on
the bus and waits on its command inbox (tether_world.service). Everything
else, and so every bit of the trajectory, comes from this module.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from tether_core.controllers import Command
from tether_core.reading import BatchReading
from tether_world.clock import Clock
from tether_world.faults import FaultPlan, Readings, TickFaults, assemble, miss_event
from tether_world.network import Mail, Router
from tether_world.simulation import Event, RunOutcome, Simulation, finish_metrics

if TYPE_CHECKING:
    from tether_world.rundir import RunDirectory

# A tick's commands: by agent index (some may be missing), or every agent's as arrays
# (control (n, 2), phi (n,)) when all answered at once.
Answers = dict[int, Command] | tuple[np.ndarray, np.ndarray]
# How a run ended early: (status, reason).
Stop = tuple[str, str]
# A controller that keeps failing gets an event when its error changes, at most this many
# per agent; every failure is counted in metrics.json (controller_errors).
MAX_ERROR_EVENTS = 10


class Agents(Protocol):
    """How the commands of a tick are gathered: the one difference between the modes."""

    def send(self, readings: Readings, faults: TickFaults) -> None:
        """Hand out state k's readings, to every agent but ``faults.no_reading``."""

    def gather(self, faults: TickFaults) -> Answers:
        """Tick k's commands; none of ``faults.no_reading`` or ``faults.command_lost``."""

    def stop_reason(self) -> str | None:
        """Why the run must stop now (a stop request), or None."""

    def notes(self, tick: int, t: float) -> list[Event]:
        """Events found while gathering (liveliness changes, dropped commands)."""

    def dead(self) -> set[int]:
        """Agents known to be gone: their missing commands are lost, not late."""

    def failed(self) -> dict[int, tuple[str, str]]:
        """Agents that answered the tick without a command: (reason, error), the reason
        ``controller_error`` (their controller raised) or ``invalid_command``."""

    def messages(self) -> tuple[dict[int, bytes], dict[int, str]]:
        """The tick's neighbour messages by sender (packed), of the commands gathered, and
        why some agents' messages were not sent."""


class SameProcessAgents:
    """What :class:`Agents` in the world's own process share (the in-process runner's, the
    learning environment's): nobody asks to stop, nothing is noted, nobody dies; the
    subclass sends, gathers, and sets the tick's ``_failed`` and ``_mail``."""

    def __init__(self) -> None:
        self._failed: dict[int, tuple[str, str]] = {}
        self._mail: tuple[dict[int, bytes], dict[int, str]] = ({}, {})

    def stop_reason(self) -> str | None:
        return None

    def notes(self, tick: int, t: float) -> list[Event]:
        return []

    def dead(self) -> set[int]:
        return set()

    def failed(self) -> dict[int, tuple[str, str]]:
        return self._failed

    def messages(self) -> tuple[dict[int, bytes], dict[int, str]]:
        return self._mail


class Pacer:
    """With realtime r > 0, keeps simulated time at r times wall-clock time."""

    def __init__(self, realtime: float, dt: float) -> None:
        self.realtime = realtime
        self.dt = dt
        self.start = time.perf_counter()

    def restart(self, tick: int = 0) -> None:
        """Pace from now on as if ``tick`` were now (after a pause or a rate change)."""
        ahead = tick * self.dt / self.realtime if self.realtime > 0 else 0.0
        self.start = time.perf_counter() - ahead

    def wait(self, tick: int) -> None:
        if self.realtime > 0:
            ahead = self.start + tick * self.dt / self.realtime - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)  # pacing, not synchronisation


class LockStep:
    """One run's tick sequence over ``sim``, with commands from ``agents``.

    ``emit`` records an event (and, in the world service, publishes it); ``run`` is
    the run directory whose tick log gets every state (None: nothing is written);
    ``on_state`` sees every state once it is logged (the world publishes it, the
    in-process runner shows progress).
    """

    def __init__(self, sim: Simulation, agents: Agents, emit: Callable[[Event], None],
                 run: RunDirectory | None = None,
                 on_state: Callable[[Simulation], None] | None = None,
                 clock: Clock | None = None) -> None:
        scenario = sim.scenario
        self.sim = sim
        self.agents = agents
        self.emit = emit
        self.rundir = run
        self.on_state = on_state
        self.clock = clock  # an operator's pause, step and rate (the world service's)
        self.plan = FaultPlan(scenario)
        self.policy = scenario.lockstep.on_miss
        self.pacer = Pacer(scenario.time.realtime, sim.dt)
        self.faults = TickFaults()
        self.last = np.zeros((sim.n, 2))  # the "hold" policy's memory
        self.missed = 0
        self.counts = {"controller_errors": 0, "commands_invalid": 0, "message_errors": 0}
        self._errors: dict[int, tuple[int, str]] = {}  # agent -> (events so far, last error)
        self._message_errors: dict[int, tuple[int, str]] = {}  # the same, for messages
        self.router = Router(sim.sensor, scenario.comm_radius, scenario.seed)
        self.mail: Mail | None = None  # the messages in the current state's readings

    def run(self) -> Stop:
        """From state 0 to the last tick, a stop request or an abort: (status, reason)."""
        self.start()
        self.pacer.restart()
        while not self.sim.done:
            self._hold()
            stop = self.step()
            if stop is not None:
                return stop
            self.pacer.wait(self.sim.tick)
        return "completed", ""

    def start(self) -> None:
        """State 0 logged and its readings handed out: what :meth:`step` needs first (for
        a caller that steps the loop itself, as tether_learn's environment does)."""
        self._state_done()
        self._hand_out()

    def step(self) -> Stop | None:
        """Tick k, whose readings are out already; a reason to stop, or None."""
        sim = self.sim
        answers = self.agents.gather(self.faults)
        reason = self.agents.stop_reason()
        if reason:
            return "stopped", reason
        for event in self.agents.notes(sim.tick, sim.t):
            self.emit(event)
        failed = self.agents.failed()
        for k, (why, error) in sorted(failed.items()):
            self._report_failure(k, why, error)
        sent, errors = self.agents.messages()
        for k, error in sorted(errors.items()):
            self._report_message_error(k, error)
        if self.rundir is not None and sent:
            self.rundir.log_messages(sim.tick, sent)
        self.router.route(sim.tick, sim.pose[:, :2], sim.pairs, sent, len(errors), self.faults)
        assembled = self._assemble(answers)
        if assembled is None:
            late = [a for k, a in enumerate(sim.agent_ids) if k not in answers]
            return "aborted", (f"the commands of {', '.join(late[:10])} did not come and the "
                               "miss policy is abort")
        control, phi, missing = assembled
        dead = self.agents.dead() if missing else set()
        for k in missing:
            event = miss_event(sim, k, self.faults, self.policy)
            if k in failed and event["cause"] == "deadline":
                event.update(kind="command_lost", cause=failed[k][0])
            elif k in dead and event["cause"] == "deadline":
                event.update(kind="command_lost", cause="agent_dead")
            self.emit(event)
            self.missed += event["kind"] == "deadline_missed"
        self.last = control
        sim.advance(control, phi)
        self.mail = None
        sim.links = None
        if not sim.done:
            self._hand_out()  # the agents work on k+1 while we measure it
        sim.message_counts = self.router.counts()
        for event in sim.measure():
            self.emit(event)
        self._state_done()
        return None

    def finish(self, status: str, reason: str, wall: float, mode: str,
               **extra: Any) -> RunOutcome:
        """metrics.json and the run's arrays, then the run_stop event (with the metrics,
        so that an orchestrator on another machine can report the run without reading
        the run directory)."""
        sim = self.sim
        sim.close()  # the plants' resources (an FMU's instances): the state stays
        metrics = finish_metrics(sim, wall, status, mode=mode)
        metrics.update(missed_deadlines=self.missed, stop_reason=reason,
                       faults=self.plan.counts, controller_errors=self.counts["controller_errors"],
                       messages=self.router.totals(),
                       message_errors=self.counts["message_errors"])
        # A command that is not two finite numbers is dropped, as a malformed one on the bus.
        extra["commands_dropped"] = extra.get("commands_dropped", 0) + self.counts[
            "commands_invalid"]
        metrics.update(extra)
        if self.rundir is not None:
            self.rundir.write_results(sim, metrics)
        self.emit({"tick": sim.tick, "t": sim.t, "kind": "run_stop", "status": status,
                   "reason": reason, "metrics": metrics})
        if self.rundir is not None:
            self.rundir.close()
        return RunOutcome(status, metrics)

    def _hand_out(self) -> None:
        """The faults of the current tick, and every agent's reading of its state."""
        sim = self.sim
        self.faults = faults = self.plan.at(sim.tick)
        for event in faults.events:
            self.emit(event)
        readings = self.plan.of_state(sim.read_batch(), sim.agent_ids, faults)
        self.mail = mail = self.router.mail(sim.tick, faults.no_reading)
        if len(mail):
            readings = with_mail(readings, mail, sim.agent_ids)
            sim.links = (mail.sender, mail.recipient)
            if self.rundir is not None:
                self.rundir.log_mail(sim.tick, mail)
        self.agents.send(readings, faults)

    def _report_failure(self, k: int, why: str, error: str) -> None:
        """An event for an agent that answered without a command: every invalid command
        (as every dropped one), a controller error when its text changes (bounded)."""
        sim = self.sim
        head = {"tick": sim.tick, "t": sim.t, "agent": sim.agent_ids[k]}
        if why == "invalid_command":
            self.counts["commands_invalid"] += 1
            self.emit({**head, "kind": "command_dropped", "reason": why, "error": error,
                       "count": 1})
            return
        self.counts["controller_errors"] += 1
        events, last = self._errors.get(k, (0, ""))
        if error != last and events < MAX_ERROR_EVENTS:
            self._errors[k] = (events + 1, error)
            kind, _, message = error.partition(": ")
            self.emit({**head, "kind": "controller_error", "exception": kind,
                       "message": message})

    def _report_message_error(self, k: int, error: str) -> None:
        """A message_error event when an agent's message error changes (bounded, as
        controller errors are); every one is counted."""
        self.counts["message_errors"] += 1
        events, last = self._message_errors.get(k, (0, ""))
        if error != last and events < MAX_ERROR_EVENTS:
            self._message_errors[k] = (events + 1, error)
            sim = self.sim
            self.emit({"tick": sim.tick, "t": sim.t, "agent": sim.agent_ids[k],
                       "kind": "message_error", "error": error})

    def _assemble(self, answers: Answers) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
        if isinstance(answers, tuple):
            control, phi = answers
            return control, phi, []
        return assemble(self.sim.n, answers, self.last, self.policy)

    def _hold(self) -> None:
        """While an operator has paused the run; then pace from here at the rate in force."""
        if self.clock is None:
            return
        sim = self.sim

        def emit(event: Event) -> None:
            self.emit({"tick": sim.tick, "t": sim.t, **event})

        if self.clock.before_tick(emit):
            self.pacer.realtime = self.clock.rate
            self.pacer.restart(sim.tick)

    def _state_done(self) -> None:
        if self.rundir is not None:
            self.rundir.log_state(self.sim)
        if self.on_state is not None:
            self.on_state(self.sim)


def with_mail(readings: Readings, mail: Mail, agent_ids: tuple[str, ...]) -> Readings:
    """The readings of a state with the neighbour messages due in them."""
    if isinstance(readings, BatchReading):
        return readings.with_messages(mail.starts(len(agent_ids)), mail.sender, mail.payloads)
    out = list(readings)
    starts = mail.starts(len(agent_ids)).tolist()
    senders = mail.sender.tolist()
    for k, r in enumerate(out):
        lo, hi = starts[k], starts[k + 1]
        if hi > lo:
            out[k] = dataclasses.replace(r, messages={
                agent_ids[senders[m]]: mail.payloads[m] for m in range(lo, hi)})
    return out
