"""Injected faults that the world applies (both modes, so both stay bit for bit equal).

Per tick k (state time k * dt) the plan says which agents get no reading
(partition, sensor drops), whose command is lost (partition, command drops),
which readings are delayed, and how the sensor's ranges and bearings are
perturbed (noise). Random draws come from the scenario's seed, on streams of
their own, in a fixed order, once per tick; so the distributed world and the
in-process runner draw the same numbers. Process faults (kill_agent,
stall_agent) are the orchestrator's: they do not change what the world does.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_core.controllers import Command
from tether_core.reading import BatchReading, SensorReading

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Event = dict[str, Any]
# A tick's readings: the sensor's batch as it is, or (noise, delays) one per agent.
Readings = BatchReading | list[SensorReading]
_DROP_STREAM, _NOISE_STREAM = 0xD509, 0x5E45


@dataclass
class TickFaults:
    """What the faults do at one tick."""

    no_reading: set[int] = field(default_factory=set)
    command_lost: set[int] = field(default_factory=set)
    delayed: dict[int, int] = field(default_factory=dict)  # agent index -> ticks
    events: list[Event] = field(default_factory=list)
    # Neighbour messages sent this tick: (recipient index or None for every agent,
    # probability) of each loss in force, each link drawn on its own (tether_world.network);
    # recipients whose messages arrive late (index -> ticks); agents cut off both ways.
    message_loss: list[tuple[int | None, float]] = field(default_factory=list)
    message_delay: dict[int, int] = field(default_factory=dict)
    partitioned: set[int] = field(default_factory=set)


class FaultPlan:
    """The scenario's world-side faults and noise, tick by tick."""

    def __init__(self, scenario: Scenario) -> None:
        self.dt = scenario.time.dt
        self.index = {a: k for k, a in enumerate(scenario.agent_ids)}
        self.faults = [f for f in scenario.faults if f.kind in ("drop_messages", "delay",
                                                                  "partition")]
        self.noise = scenario.noise
        self._drops = np.random.default_rng([scenario.seed, _DROP_STREAM])
        self._noise = np.random.default_rng([scenario.seed, _NOISE_STREAM])
        self.max_delay = max((f.ticks for f in self.faults
                              if f.kind == "delay" and f.channel == "sensor"), default=0)
        self._history: deque[list[SensorReading]] = deque(maxlen=self.max_delay + 1)
        self._active: set[int] = set()
        self.counts: dict[str, int] = {}

    @property
    def transparent(self) -> bool:
        """Readings pass through unchanged (no noise, no delays): batches may skip
        :meth:`readings`, which would return them as they are."""
        return not (self.noise.range_std or self.noise.bearing_std) and self.max_delay == 0

    def at(self, tick: int) -> TickFaults:
        """The faults of tick ``tick``; call once per tick, in order."""
        out = TickFaults()
        t = tick * self.dt
        for k, f in enumerate(self.faults):
            on = f.start <= t < f.end
            if on != (k in self._active):
                (self._active.add if on else self._active.discard)(k)
                out.events.append({"tick": tick, "t": t, "kind": "fault_start" if on
                                   else "fault_end", "fault": f.model_dump(by_alias=True)})
            if not on:
                continue
            if f.kind == "partition":
                cut = {self.index[a] for a in f.agents}
                out.no_reading |= cut
                out.command_lost |= cut
                out.partitioned |= cut
            elif f.kind == "delay" and f.channel == "neighbour":
                out.message_delay[self.index[f.agent]] = f.ticks
            elif f.kind == "delay":
                out.delayed[self.index[f.agent]] = f.ticks
            elif f.channel == "neighbour":  # drawn per link when the messages are routed
                out.message_loss.append(
                    (None if f.agent is None else self.index[f.agent], f.probability))
            elif self._drops.random() < f.probability:
                assert f.agent is not None  # (required for the sensor and command channels)
                target = out.no_reading if f.channel == "sensor" else out.command_lost
                target.add(self.index[f.agent])
                self._count(f"{f.channel}_dropped")
        return out

    def of_state(self, batch: BatchReading, agent_ids: Sequence[str],
                 faults: TickFaults) -> Readings:
        """What the agents' sensors give of one state (``batch``: the sensor's plain
        readings of it): the batch as it is when the plan is transparent, else every
        reading with noise and delays. Once per tick, in order (the world, and replay)."""
        if self.transparent:
            return batch
        return self.readings(batch.readings(agent_ids), faults)

    def readings(self, readings: list[SensorReading], faults: TickFaults) -> list[SensorReading]:
        """Noise on every reading, then the delays (from the noisy history)."""
        if self.noise.range_std or self.noise.bearing_std:
            readings = [self._noisy(r) for r in readings]
        self._history.append(readings)
        out = list(readings)
        for agent, ticks in faults.delayed.items():
            old = self._history[max(0, len(self._history) - 1 - ticks)][agent]
            out[agent] = dataclasses.replace(old, tick=readings[agent].tick, t=readings[agent].t)
        return out

    def _noisy(self, r: SensorReading) -> SensorReading:
        return dataclasses.replace(r, neighbor_rel=self._perturb(r.neighbor_rel),
                                   obstacle_rel=self._perturb(r.obstacle_rel))

    def _perturb(self, rel: Any) -> list[list[float]]:
        out = []
        for x, y in rel:
            rng = math.sqrt(x * x + y * y) + self.noise.range_std * float(self._noise.normal())
            bearing = math.atan2(y, x) + self.noise.bearing_std * float(self._noise.normal())
            out.append([rng * math.cos(bearing), rng * math.sin(bearing)])
        return out

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1


def assemble(
    n: int, got: dict[int, Command], last: np.ndarray, policy: str,
) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
    """Commands in agent order, with the miss policy for the missing; None means abort.

    Returns (control, phi, missing agent indices).
    """
    control = np.empty((n, 2))
    phi = np.empty(n)
    missing = []
    for k in range(n):
        command = got.get(k)
        if command is not None:
            control[k], phi[k] = command.control, command.phi
            continue
        missing.append(k)
        if policy == "abort":
            return None
        control[k] = last[k] if policy == "hold" else 0.0
        phi[k] = np.nan
    return control, phi, missing


def miss_event(sim: Any, k: int, faults: TickFaults, policy: str) -> Event:
    """The event for agent k's missing command: lost to a fault, or late."""
    cause = ("no_reading" if k in faults.no_reading else
             "command_lost" if k in faults.command_lost else "deadline")
    kind = "deadline_missed" if cause == "deadline" else "command_lost"
    return {"tick": sim.tick, "t": sim.t, "kind": kind, "agent": sim.agent_ids[k],
            "cause": cause, "policy": policy}
