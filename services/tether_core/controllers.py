"""Per-agent controllers: the task parameters one agent knows, and its one piece of state.

The world never calls these; an agent process (or the in-process runner,
which stands in for all agent processes) builds one controller per agent
(tether_agent.registry, from the scenario) and feeds it that agent's readings
in tick order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tether_core.formation import FormationParams, formation_control
from tether_core.formation_batch import FormationBatch
from tether_core.reading import BatchReading, SensorReading
from tether_core.rendezvous import HeadingMemory, RendezvousParams, rendezvous_control


@dataclass(frozen=True)
class Command:
    """An agent's answer to one reading: the control vector and phi_i (diagnostic)."""

    tick: int
    control: tuple[float, float]  # [ux, uy] or [v, w]
    phi: float


class Controller(Protocol):
    """What an agent runs: a reading in, a command out."""

    def step(self, reading: SensorReading) -> Command: ...


class FormationController:
    """Stateless: u_i = -K grad phi_i of the current reading."""

    def __init__(self, params: FormationParams) -> None:
        self.params = params

    def step(self, reading: SensorReading) -> Command:
        control, phi = formation_control(reading, self.params)
        return Command(reading.tick, control, phi)


class RendezvousController:
    """Carries theta_d of the previous tick, for the d(theta_d)/dt estimate."""

    def __init__(self, params: RendezvousParams) -> None:
        self.params = params
        self.memory: HeadingMemory | None = None

    def step(self, reading: SensorReading) -> Command:
        control, phi, self.memory = rendezvous_control(reading, self.params, self.memory)
        return Command(reading.tick, control, phi)


class BatchController(Protocol):
    """Several agents' controllers at once: a batch of their readings in, their commands
    out as (controls (n, 2), phi (n,)), row r for agent ``batch.agents[r]``."""

    def step(self, batch: BatchReading) -> tuple[np.ndarray, np.ndarray]: ...


# Below this many agents a batch goes agent by agent: numpy's per-call cost outweighs
# what vectorising saves (both give the same bits).
SMALL_BATCH = 24


class FormationBatchController:
    """The formation law vectorised over the agents (bit for bit the scalar law)."""

    def __init__(self, law: FormationBatch, each: EachAgent) -> None:
        self.law = law
        self.each = each

    def step(self, batch: BatchReading) -> tuple[np.ndarray, np.ndarray]:
        if batch.n < SMALL_BATCH:
            return self.each.step(batch)
        return self.law.control(batch)


class EachAgent:
    """Any controllers, one agent after the other, on their own readings."""

    def __init__(self, agent_ids: Sequence[str], controllers: dict[int, Controller]) -> None:
        self.agent_ids = agent_ids
        self.controllers = controllers

    def step(self, batch: BatchReading) -> tuple[np.ndarray, np.ndarray]:
        commands = [self.controllers[k].step(r) for k, r in
                    zip(batch.agents.tolist(), batch.readings(self.agent_ids), strict=True)]
        control = np.array([c.control for c in commands], dtype=np.float64).reshape(-1, 2)
        return control, np.array([c.phi for c in commands], dtype=np.float64)
