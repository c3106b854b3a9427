"""The scenario's controllers: which law each agent runs, with the parameters it knows.

This is where a scenario meets the mathematics: tether_core's laws know no
scenario, only their own parameters, and this module reads the scenario's
task section to build them, one controller per agent (and one batch
controller per agent host).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from tether_core.controllers import (
    BatchController,
    Controller,
    EachAgent,
    FormationBatchController,
    FormationController,
    RendezvousController,
)
from tether_core.formation import FormationParams
from tether_core.formation_batch import FormationBatch
from tether_core.rendezvous import RendezvousParams

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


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


def make_batch_controller(scenario: Scenario, agents: Sequence[int],
                          controllers: Sequence[Controller]) -> BatchController:
    """The batch controller of the agents ``agents`` (scenario indices), whose own
    controllers are ``controllers`` (rendezvous keeps its state in them)."""
    if scenario.task.kind == "formation":
        index = {a: k for k, a in enumerate(scenario.agent_ids)}
        params = [c.params for c in controllers if isinstance(c, FormationController)]
        return FormationBatchController(FormationBatch.build(params, agents, index),
                                        EachAgent(scenario.agent_ids,
                                                  dict(zip(agents, controllers, strict=True))))
    return EachAgent(scenario.agent_ids, dict(zip(agents, controllers, strict=True)))
