"""Per-agent controllers: the task parameters one agent knows, and its one piece of state.

The world never calls these; an agent process (or the in-process runner,
which stands in for all agent processes) builds one controller per agent with
:func:`make_controller` and feeds it that agent's readings in tick order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from tether_core.batch import BatchReading
from tether_core.formation import FormationParams, formation_control
from tether_core.formation_batch import FormationBatch
from tether_core.rendezvous import HeadingMemory, RendezvousParams, rendezvous_control
from tether_core.sensing import SensorReading

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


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


def formation_params(scenario: Scenario, agent_id: str) -> FormationParams:
    """Agent ``agent_id``'s offsets c_ij = shape[i] - shape[j] over its desired edges."""
    return all_formation_params(scenario, [agent_id])[0]


def all_formation_params(scenario: Scenario, agent_ids: Sequence[str]) -> list[FormationParams]:
    """:func:`formation_params` of several agents, with one pass over the edges."""
    task = scenario.task
    assert task.kind == "formation"
    wanted = set(agent_ids)
    near: dict[str, list[str]] = {a: [] for a in agent_ids}
    for a, b in task.edges:
        if a in wanted:
            near[a].append(b)
        if b in wanted:
            near[b].append(a)
    return [_formation_params(scenario, a, near[a]) for a in agent_ids]


def _formation_params(scenario: Scenario, agent_id: str, others: list[str]) -> FormationParams:
    task = scenario.task
    assert task.kind == "formation"
    me = task.shape[agent_id]
    offsets: dict[str, tuple[float, float]] = {}
    for other in others:
        there = task.shape[other]
        offsets[other] = (me[0] - there[0], me[1] - there[1])
    return FormationParams(
        offsets=offsets,
        alpha=task.alpha,
        gain=task.gain,
        collision_buffer=task.collision_buffer,
        connectivity_buffer=task.connectivity_buffer,
        sensing_radius=scenario.world.sensing_radius,
    )


def rendezvous_params(scenario: Scenario, agent_id: str) -> RendezvousParams:
    """Robot ``agent_id``'s constants; only informed robots are told the goal."""
    task = scenario.task
    assert task.kind == "rendezvous"
    informed = agent_id in task.informed
    return RendezvousParams(
        informed=informed,
        goal=(task.goal[0], task.goal[1]) if informed else (0.0, 0.0),
        goal_heading=task.goal_heading if informed else 0.0,
        alpha=task.alpha,
        epsilon=task.epsilon,
        gain_linear=task.gain_linear,
        gain_angular=task.gain_angular,
        collision_buffer=task.collision_buffer,
        connectivity_buffer=task.connectivity_buffer,
        sensing_radius=scenario.world.sensing_radius,
        heading_mode=task.heading_mode,
    )


def make_controller(scenario: Scenario, agent_id: str) -> Controller:
    """The controller agent ``agent_id`` runs for ``scenario``'s task."""
    return make_controllers(scenario, [agent_id])[0]


def make_controllers(scenario: Scenario, agent_ids: Sequence[str]) -> list[Controller]:
    """:func:`make_controller` for several agents (one pass over the formation's edges)."""
    if scenario.task.kind == "formation":
        return [FormationController(p) for p in all_formation_params(scenario, agent_ids)]
    return [RendezvousController(rendezvous_params(scenario, a)) for a in agent_ids]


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

    def __init__(self, scenario: Scenario, controllers: dict[int, Controller]) -> None:
        self.agent_ids = scenario.agent_ids
        self.controllers = controllers

    def step(self, batch: BatchReading) -> tuple[np.ndarray, np.ndarray]:
        commands = [self.controllers[k].step(r) for k, r in
                    zip(batch.agents.tolist(), batch.readings(self.agent_ids), strict=True)]
        control = np.array([c.control for c in commands], dtype=np.float64).reshape(-1, 2)
        return control, np.array([c.phi for c in commands], dtype=np.float64)


def make_batch_controller(scenario: Scenario, agents: Sequence[int],
                          controllers: Sequence[Controller]) -> BatchController:
    """The batch controller of the agents ``agents`` (scenario indices), whose own
    controllers are ``controllers`` (rendezvous keeps its state in them)."""
    if scenario.task.kind == "formation":
        index = {a: k for k, a in enumerate(scenario.agent_ids)}
        params = [c.params for c in controllers if isinstance(c, FormationController)]
        return FormationBatchController(FormationBatch.build(params, agents, index),
                                        EachAgent(scenario, dict(zip(agents, controllers,
                                                                     strict=True))))
    return EachAgent(scenario, dict(zip(agents, controllers, strict=True)))
