"""The in-process reference run: the world's simulation and every agent's controller in
one process, with no bus. The distributed run is checked against it bit for bit.

The tick sequence is tether_world.lockstep's, as in the world service; only the
way commands are gathered differs (:class:`LocalAgents`: call the controllers).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from tether_agent.team import Failure, Replies, Team, commands_by_agent
from tether_core.controllers import Command
from tether_core.reading import BatchReading, SensorReading
from tether_world.faults import Readings, TickFaults
from tether_world.lockstep import Answers, LockStep, SameProcessAgents
from tether_world.rundir import RunDirectory
from tether_world.simulation import Event, RunOutcome, Simulation

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Progress = Callable[[int, int, str], None]  # (tick, ticks, note)


class LocalAgents(SameProcessAgents):
    """Every agent's controller, called here (a lockstep.Agents): all agents at once
    through their classes' ``step_batch`` when every agent gets its plain reading,
    otherwise one agent after the other. Both give the same bits."""

    def __init__(self, scenario: Scenario) -> None:
        super().__init__()
        self.team = Team(scenario, range(len(scenario.agent_ids)))
        self.readings: Readings = []

    def send(self, readings: Readings, faults: TickFaults) -> None:
        self.readings = readings

    def gather(self, faults: TickFaults) -> Answers:
        readings = self.readings
        lost = faults.command_lost  # lost on the way: the world would never see them
        if isinstance(readings, BatchReading):
            cut = sorted(faults.no_reading)
            batch = readings.without(cut) if cut else readings
            replies = self.team.answer(batch)
            commands = replies.commands
            if isinstance(commands, tuple) and not cut and not lost:
                self._failed = replies.failed
                self._mail = replies.mail()
                return commands  # every agent answered: the arrays as they are
            by_agent = commands_by_agent(commands, batch)
        else:
            replies = self._one_by_one(readings, faults)
            by_agent = commands_by_agent(replies.commands, None)
        self._failed = {k: f for k, f in replies.failed.items() if k not in lost}
        messages, errors = replies.mail()  # a message goes with its command, or is lost
        self._mail = ({k: m for k, m in messages.items() if k not in lost},
                      {k: e for k, e in errors.items() if k not in lost})
        return {k: c for k, c in by_agent.items() if k not in lost}

    def _one_by_one(self, readings: list[SensorReading], faults: TickFaults) -> Replies:
        out: dict[int, Command] = {}
        failed: dict[int, Failure] = {}
        for k, reading in enumerate(readings):
            if k not in faults.no_reading:
                got = self.team.answer_one(k, reading)
                if isinstance(got, Command):
                    out[k] = got
                else:
                    failed[k] = got
        return Replies(out, failed)



def run_inprocess(
    scenario: Scenario,
    run: RunDirectory | None = None,
    progress: Progress | None = None,
) -> tuple[Simulation, RunOutcome]:
    """Run ``scenario`` to its last tick (or Ctrl-C); write ``run`` if given."""
    sim = Simulation(scenario)

    def emit(event: Event) -> None:
        if run is not None:
            run.event(event)

    def on_state(s: Simulation) -> None:
        if progress is not None:
            progress(s.tick, s.ticks, "")

    if run is not None:
        run.write_scenario(scenario)
    lockstep = LockStep(sim, LocalAgents(scenario), emit, run, on_state)
    emit({"tick": 0, "t": 0.0, "kind": "run_start", "mode": "inprocess"})
    started = time.perf_counter()
    try:
        status, reason = lockstep.run()
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted (Ctrl-C)"
    # How the run was made (the distributed run writes the same keys).
    outcome = lockstep.finish(status, reason, time.perf_counter() - started, "inprocess",
                              wire=None, agent_processes=0, processes_started=0)
    return sim, outcome
