"""The in-process reference run: the world's simulation and every agent's controller in
one process, with no bus. The distributed run is checked against it bit for bit.

The tick sequence is tether_world.lockstep's, as in the world service; only the
way commands are gathered differs (:class:`LocalAgents`: call the controllers).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from tether_agent.registry import make_batch_controller, make_controllers
from tether_core.controllers import Command
from tether_core.reading import BatchReading
from tether_world.faults import TickFaults
from tether_world.lockstep import Answers, LockStep, Readings
from tether_world.rundir import RunDirectory
from tether_world.simulation import Event, RunOutcome, Simulation

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Progress = Callable[[int, int], None]


class LocalAgents:
    """Every agent's controller, called here (a lockstep.Agents).

    All agents at once through the batch controller when every agent gets its
    plain reading; otherwise one agent after the other. Both give the same bits.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.agent_ids = scenario.agent_ids
        self.controllers = make_controllers(scenario, self.agent_ids)
        self.batch = make_batch_controller(scenario, range(len(self.agent_ids)),
                                           self.controllers)
        self.readings: Readings = []

    def send(self, readings: Readings, faults: TickFaults) -> None:
        self.readings = readings

    def gather(self, faults: TickFaults) -> Answers:
        readings = self.readings
        if isinstance(readings, BatchReading):
            if not faults.no_reading:
                control, phi = self.batch.step(readings)
                if not faults.command_lost:
                    return control, phi
                return {k: Command(readings.tick, (c[0], c[1]), p) for k, (c, p) in
                        enumerate(zip(control.tolist(), phi.tolist(), strict=True))
                        if k not in faults.command_lost}
            readings = readings.readings(self.agent_ids)
        got = {}
        for k, reading in enumerate(readings):
            if k in faults.no_reading:
                continue
            command = self.controllers[k].step(reading)
            if k not in faults.command_lost:
                got[k] = command
        return got

    def stop_reason(self) -> str | None:
        return None

    def notes(self, tick: int, t: float) -> list[Event]:
        return []

    def dead(self) -> set[int]:
        return set()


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
            progress(s.tick, s.ticks)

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
