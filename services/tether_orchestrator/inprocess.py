"""The in-process reference run: the world's simulation and every agent's controller in
one process, with no bus. The distributed run is checked against it bit for bit."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from tether_core.controllers import (
    BatchController,
    Command,
    Controller,
    make_batch_controller,
    make_controllers,
)
from tether_world.faults import FaultPlan, TickFaults, assemble, miss_event
from tether_world.rundir import RunDirectory
from tether_world.simulation import Event, RunOutcome, Simulation, finish_metrics

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Progress = Callable[[int, int], None]


def _pace(start: float, tick: int, dt: float, realtime: float) -> None:
    """With realtime r > 0, keep simulated time at r times wall-clock time."""
    if realtime > 0:
        ahead = start + tick * dt / realtime - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)


def _commands(sim: Simulation, plan: FaultPlan, faults: TickFaults,
              controllers: list[Controller], batch: BatchController, last: np.ndarray,
              policy: str) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
    """This tick's commands in agent order with the miss policy applied, as
    :func:`assemble` gives them (None: abort).

    All agents at once through the batch controller when every agent gets its plain
    reading; otherwise one agent after the other. Both give the same bits.
    """
    if plan.transparent and not faults.no_reading:
        control, phi = batch.step(sim.read_batch())
        if not faults.command_lost:
            return control, phi, []
        return assemble(sim.n, {k: Command(sim.tick, (c[0], c[1]), p) for k, (c, p) in
                                enumerate(zip(control.tolist(), phi.tolist(), strict=True))
                                if k not in faults.command_lost}, last, policy)
    got = {}
    for k, reading in enumerate(plan.readings(sim.readings(), faults)):
        if k in faults.no_reading:
            continue
        command = controllers[k].step(reading)
        if k not in faults.command_lost:
            got[k] = command
    return assemble(sim.n, got, last, policy)


def run_inprocess(
    scenario: Scenario,
    run: RunDirectory | None = None,
    progress: Progress | None = None,
) -> tuple[Simulation, RunOutcome]:
    """Run ``scenario`` to its last tick (or Ctrl-C); write ``run`` if given."""
    sim = Simulation(scenario)
    controllers = make_controllers(scenario, sim.agent_ids)
    batch = make_batch_controller(scenario, range(sim.n), controllers)

    def emit(event: Event) -> None:
        if run is not None:
            run.event(event)

    if run is not None:
        run.write_scenario(scenario)
        run.log_state(sim)
    emit({"tick": 0, "t": 0.0, "kind": "run_start", "mode": "inprocess"})
    status = "completed"
    started = time.perf_counter()
    plan = FaultPlan(scenario)
    last = np.zeros((sim.n, 2))
    try:
        while not sim.done:
            faults = plan.at(sim.tick)
            for event in faults.events:
                emit(event)
            assembled = _commands(sim, plan, faults, controllers, batch, last,
                                  scenario.lockstep.on_miss)
            if assembled is None:
                status = "aborted"
                break
            control, phi, missing = assembled
            for k in missing:
                emit(miss_event(sim, k, faults, scenario.lockstep.on_miss))
            last = control
            for event in sim.step(control, phi):
                emit(event)
            if run is not None:
                run.log_state(sim)
            if progress is not None:
                progress(sim.tick, sim.ticks)
            _pace(started, sim.tick, sim.dt, scenario.time.realtime)
    except KeyboardInterrupt:
        status = "interrupted"
    wall = time.perf_counter() - started
    metrics = finish_metrics(sim, wall, status, mode="inprocess")
    metrics["faults"] = plan.counts
    emit({"tick": sim.tick, "t": sim.t, "kind": "run_stop", "status": status})
    if run is not None:
        run.write_results(sim, metrics)
        run.close()
    return sim, RunOutcome(status, metrics)

