"""Per-agent controllers: the task parameters one agent knows, and its one piece of state.

The world never calls these; an agent process (or the in-process runner,
which stands in for all agent processes) builds one controller per agent with
:func:`make_controller` and feeds it that agent's readings in tick order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from tether_core.formation import FormationParams, formation_control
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
    task = scenario.task
    assert task.kind == "formation"
    me = task.shape[agent_id]
    offsets: dict[str, tuple[float, float]] = {}
    for a, b in task.edges:
        other = b if a == agent_id else a if b == agent_id else None
        if other is not None:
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
    if scenario.task.kind == "formation":
        return FormationController(formation_params(scenario, agent_id))
    return RendezvousController(rendezvous_params(scenario, agent_id))
