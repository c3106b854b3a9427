"""The paper's two laws as controllers of the public API, registered as ``formation`` and
``rendezvous`` in the entry-point group ``tether.controllers`` like anyone's.

They read their constants from the task section in :class:`AgentInfo` (what the
paper's agent i knows: its own desired offsets, the gains, and the goal if it is
informed) and run tether_core's laws, which are written on plain floats.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Literal, Self

import numpy as np
from pydantic import Field

from tether_agent.api import AgentInfo, Batch, Command, Controller, P, Params, Reading, batch_data
from tether_core import controllers as core
from tether_core.controllers import SMALL_BATCH, FormationController, RendezvousController
from tether_core.formation import FormationParams
from tether_core.formation_batch import FormationBatch
from tether_core.reading import SensorReading
from tether_core.rendezvous import RendezvousParams
from tether_core.rendezvous_batch import RendezvousBatch
from tether_schemas.scenario import FormationTask, RendezvousTask


class _PaperLaw(Controller[P]):
    """A law of tether_core, written on plain floats: its batches skip the arrays of
    :class:`Reading` (the same floats, converted once for the whole batch)."""

    law: FormationController | RendezvousController
    # Whether tether_agent.team may call _step_plain: not for a subclass with its own step.
    _plain: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._plain = cls.step is _PaperLaw.step

    def step(self, reading: Reading) -> Command:
        return self._step_plain(reading.sensor_reading())

    def _step_plain(self, reading: SensorReading) -> Command:
        """:meth:`step` on the sensor's own reading (the public Reading's arrays would go
        back to floats)."""
        c = self._law_command(reading)
        return Command(c.control, c.phi)

    def _law_command(self, reading: SensorReading) -> core.Command:
        """The law's own command for the sensor's reading (tether_agent.team takes this
        way for the paper's laws, and checks it as it checks a :class:`Command`)."""
        return self.law.step(reading)

    @classmethod
    def step_batch(cls, controllers: Sequence[Self],
                   batch: Batch) -> list[Command] | tuple[np.ndarray, np.ndarray]:
        plain = batch_data(batch).readings(batch.agent_ids, messages=False)  # (reads none)
        out = []
        for c, r in zip(controllers, plain, strict=True):
            answer = c.law.step(r)
            out.append(Command(answer.control, answer.phi))
        return out


class Formation(_PaperLaw[Params]):
    """Kan, Shea and Dixon's formation law: u_i = -K grad phi_i, with the navigation
    function over the desired edges, collision and connectivity barriers. Its constants
    (alpha, K, delta_1, delta_2, the shape) come from the formation task."""

    dynamics: ClassVar[tuple[str, ...]] = ("single_integrator",)
    tasks: ClassVar[tuple[str, ...]] = ("formation",)

    def __init__(self, agent: AgentInfo, params: Params) -> None:
        super().__init__(agent, params)
        self.law: FormationController = FormationController(formation_params(agent))
        self._batch: FormationBatch | None = None

    @classmethod
    def step_batch(cls, controllers: Sequence[Self],
                   batch: Batch) -> list[Command] | tuple[np.ndarray, np.ndarray]:
        """Vectorised over the agents, bit for bit the scalar law (numpy's per-call cost
        outweighs what that saves below SMALL_BATCH agents)."""
        if len(batch) < SMALL_BATCH:
            return super().step_batch(controllers, batch)
        return _formation_batch(controllers, batch).control(batch_data(batch))


def _formation_batch(controllers: Sequence[Formation], batch: Batch) -> FormationBatch:
    """The batch law of these agents, kept by the first of them. A batch law serves any
    subset of its agents (those of a tick on which some got no reading), so it is built
    again only for agents it does not know."""
    first = controllers[0]
    rows = batch_data(batch).agents
    law = first._batch
    if law is None or not np.all(np.isin(rows, law.agents)):
        index = {a: k for k, a in enumerate(batch.agent_ids)}
        params = [c.law.params for c in controllers]
        law = first._batch = FormationBatch.build(params, rows.tolist(), index)
    return law


class RendezvousParamsModel(Params):
    heading_mode: Literal["paper", "reverse"] | None = Field(
        None, description='"paper" (the law as published) or "reverse" (reaches theta*, '
        "docs/heading.md); default: the task's heading_mode.")


class Rendezvous(_PaperLaw[RendezvousParamsModel]):
    """Kan, Shea and Dixon's rendezvous law for unicycles: the dipolar navigation function
    for informed robots, consensus for followers; v_i = k_v |grad phi_i| cos(theta_i -
    theta_di), w_i = -k_w (theta_i - theta_di) + d(theta_di)/dt. Its constants come from
    the rendezvous task; ``heading_mode`` ("paper" or "reverse", docs/heading.md)
    overrides the task's."""

    Params: ClassVar[type[Params]] = RendezvousParamsModel
    dynamics: ClassVar[tuple[str, ...]] = ("unicycle",)
    tasks: ClassVar[tuple[str, ...]] = ("rendezvous",)

    def __init__(self, agent: AgentInfo, params: RendezvousParamsModel) -> None:
        super().__init__(agent, params)
        self.law: RendezvousController = RendezvousController(
            rendezvous_params(agent, params.heading_mode))
        # The batch law this robot belongs to, and whether it (not self.law) holds the
        # robot's memory, theta_d of its last tick: one of the two has it at any time.
        self._batch: RendezvousBatch | None = None
        self._held = False

    def _law_command(self, reading: SensorReading) -> core.Command:
        self._reclaim()
        return super()._law_command(reading)

    def _reclaim(self) -> None:
        """Take the robot's memory back from its batch law, to step on its own."""
        if self._held:
            assert self._batch is not None
            self.law.memory = self._batch.memory(self.agent.index)
            self._held = False

    @classmethod
    def step_batch(cls, controllers: Sequence[Self],
                   batch: Batch) -> list[Command] | tuple[np.ndarray, np.ndarray]:
        """Vectorised over the robots, bit for bit the scalar law tick after tick (numpy's
        per-call cost outweighs what that saves below SMALL_BATCH robots). Each robot's
        memory moves between its scalar law and the batch law as it is stepped by one or
        the other."""
        members = controllers
        law = _rendezvous_batch(members, batch) if len(batch) >= SMALL_BATCH else None
        if law is None:
            for c in members:
                c._reclaim()
            return super().step_batch(controllers, batch)
        for c in members:
            if not c._held:
                law.remember(c.agent.index, c.law.memory)
                c._held = True
        return law.control(batch_data(batch))


def _rendezvous_batch(members: Sequence[Rendezvous], batch: Batch) -> RendezvousBatch | None:
    """The batch law of these robots, known to each of them. It serves any subset of its
    robots (a tick on which some got no reading), so it is built again only for robots it
    does not know; None if the robots do not share the law's constants."""
    rows = batch_data(batch).agents
    law = members[0]._batch
    if law is None or not np.all(np.isin(rows, law.agents)):
        try:
            law = RendezvousBatch.build([c.law.params for c in members], rows.tolist())
        except ValueError:
            return None
        for c in members:
            c._reclaim()  # from the law it belonged to
            c._batch = law
    return law


# One pass over the formation's edges serves every agent of a run (10,000 agents would
# otherwise scan 20,000 edges each); the last task's table only, by identity.
_near: tuple[Any, dict[str, list[str]]] | None = None


def _desired_neighbours(task: FormationTask) -> dict[str, list[str]]:
    global _near
    if _near is None or _near[0] is not task:
        near: dict[str, list[str]] = {a: [] for a in task.shape}
        for a, b in task.edges:
            near[a].append(b)
            near[b].append(a)
        _near = (task, near)
    return _near[1]


def formation_params(agent: AgentInfo) -> FormationParams:
    """Agent i's offsets c_ij = shape[i] - shape[j] over its desired edges, and the law's
    constants."""
    task = agent.task
    assert isinstance(task, FormationTask), "the formation law needs a formation task"
    me = task.shape[agent.id]
    offsets: dict[str, tuple[float, float]] = {}
    for other in _desired_neighbours(task)[agent.id]:
        there = task.shape[other]
        offsets[other] = (me[0] - there[0], me[1] - there[1])
    return FormationParams(offsets=offsets, alpha=task.alpha, gain=task.gain,
                           collision_buffer=task.collision_buffer,
                           connectivity_buffer=task.connectivity_buffer,
                           sensing_radius=agent.sensing_radius)


def rendezvous_params(agent: AgentInfo, heading_mode: str | None = None) -> RendezvousParams:
    """Robot i's constants; only informed robots are told the goal."""
    task = agent.task
    assert isinstance(task, RendezvousTask), "the rendezvous law needs a rendezvous task"
    informed = agent.informed
    return RendezvousParams(
        informed=informed,
        goal=(task.goal[0], task.goal[1]) if informed else (0.0, 0.0),
        goal_heading=task.goal_heading if informed else 0.0,
        alpha=task.alpha, epsilon=task.epsilon, gain_linear=task.gain_linear,
        gain_angular=task.gain_angular, collision_buffer=task.collision_buffer,
        connectivity_buffer=task.connectivity_buffer, sensing_radius=agent.sensing_radius,
        heading_mode=heading_mode or task.heading_mode,
    )
