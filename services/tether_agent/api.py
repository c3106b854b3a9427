"""The controller API that users program against (re-exported by ``import tether``).

A controller is a class: Tether builds one instance per agent,
``Cls(agent: AgentInfo, params: Cls.Params)``, and calls ``step(reading)`` once
per tick with what that agent's own sensor read; ``step`` returns a
:class:`Command`. The same instance serves the whole run, so it may keep
memory between ticks. ``step_batch`` (a class method) answers several agents
of one agent host at once; its default calls ``step`` agent by agent, and a
law may override it to vectorise (the results must be the same).

A controller must not read the wall clock or global random state (``time``,
``random``, ``np.random``): the in-process reference run and the distributed
run must give the same trajectory bit for bit, and only what an agent reads
and its own ``agent.rng`` are the same in both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from tether_core.reading import BatchReading, SensorReading

DYNAMICS = ("single_integrator", "unicycle")
_AGENT_STREAM = 0xA6E7  # the agents' rng streams, apart from the world's fault streams


class Params(BaseModel):
    """Base of a controller's parameters: unknown keys are errors, values are read-only."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _frozen(a: Any, shape: tuple[int, ...]) -> np.ndarray:
    out = np.array(a, dtype=np.float64).reshape(shape)
    out.flags.writeable = False
    return out


def _view(a: np.ndarray) -> np.ndarray:
    out = a.view()
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Reading:
    """What one agent's range sensor read of state k (DESIGN.md): local information only.

    ``neighbor_rel[j]`` is p_j - p_i of neighbour ``neighbor_ids[j]`` (m), within the
    sensing radius, in the scenario's agent order; ``neighbor_heading[j]`` is
    wrap(theta_j - theta_i) (0 for single integrators); ``obstacle_rel`` are the
    obstacles in range, p_k - p_i; ``boundary`` is the nearest point of the
    workspace boundary minus p_i; ``heading`` the agent's own compass heading;
    ``position`` its own absolute position, for informed agents only (else None).
    Arrays are float64 and read-only.
    """

    tick: int
    t: float
    neighbor_ids: tuple[str, ...]
    neighbor_rel: np.ndarray  # (k, 2)
    neighbor_heading: np.ndarray  # (k,)
    obstacle_rel: np.ndarray  # (m, 2)
    boundary: np.ndarray  # (2,)
    heading: float
    position: np.ndarray | None = None  # (2,), informed agents only

    @classmethod
    def of(cls, r: SensorReading) -> Reading:
        """The public reading of the sensor's (the same float64s)."""
        return cls(tick=r.tick, t=r.t, neighbor_ids=tuple(r.neighbor_ids),
                   neighbor_rel=_frozen(r.neighbor_rel, (-1, 2)),
                   neighbor_heading=_frozen(r.neighbor_heading, (-1,)),
                   obstacle_rel=_frozen(r.obstacle_rel, (-1, 2)),
                   boundary=_frozen(r.boundary, (2,)), heading=float(r.heading),
                   position=None if r.position is None else _frozen(r.position, (2,)))

    def sensor_reading(self) -> SensorReading:
        """Back to plain floats, for the laws written on lists (tether_core)."""
        return SensorReading(
            tick=self.tick, t=self.t, neighbor_ids=self.neighbor_ids,
            neighbor_rel=self.neighbor_rel.tolist(),
            neighbor_heading=self.neighbor_heading.tolist(),
            obstacle_rel=self.obstacle_rel.tolist(), boundary=self.boundary.tolist(),
            heading=self.heading,
            position=None if self.position is None else self.position.tolist())


@dataclass(frozen=True)
class Batch:
    """The readings of several agents of one host at one tick, as flat arrays
    (``readings``: tether_core.reading.BatchReading), for :meth:`Controller.step_batch`.

    Row r is agent ``readings.agents[r]``'s (a scenario index); its neighbours are the
    rows ``readings.starts[r]:readings.starts[r + 1]`` of the neighbour arrays.
    """

    readings: BatchReading
    agent_ids: Sequence[str]  # the scenario's ids, to name neighbours

    def __len__(self) -> int:
        return self.readings.n

    def reading(self, r: int) -> Reading:
        """Row r as one agent's :class:`Reading` (read-only views of the batch's arrays)."""
        b = self.readings
        lo, hi = int(b.starts[r]), int(b.starts[r + 1])
        olo, ohi = int(b.obstacle_starts[r]), int(b.obstacle_starts[r + 1])
        return Reading(
            tick=b.tick, t=b.t,
            neighbor_ids=tuple(self.agent_ids[j] for j in b.neighbor[lo:hi].tolist()),
            neighbor_rel=_view(b.neighbor_rel[lo:hi]),
            neighbor_heading=_view(b.neighbor_heading[lo:hi]),
            obstacle_rel=_view(b.obstacle_rel[olo:ohi]), boundary=_view(b.boundary[r]),
            heading=float(b.heading[r]),
            position=_view(b.position[r]) if b.informed[r] else None)

    def take(self, rows: Sequence[int]) -> Batch:
        """The batch of rows ``rows`` only (ascending)."""
        cut = sorted(set(range(len(self))) - set(rows))
        return Batch(self.readings.without(cut) if cut else self.readings, self.agent_ids)


@dataclass(frozen=True)
class Command:
    """An agent's answer to one reading: ``control`` is [ux, uy] (single integrator) or
    [v, w] (unicycle); ``phi`` an optional diagnostic (the paper's phi_i).

    Not validated here: a command that is not two finite numbers is dropped by the
    world (counted, an event), as a malformed command on the bus is.
    """

    control: tuple[float, float] | Sequence[float] | np.ndarray
    phi: float = 0.0


@dataclass(frozen=True)
class AgentInfo:
    """What an agent knows of itself and its task before the first reading.

    ``task`` is the scenario's validated task section (read-only): a formation's
    ``shape`` and ``edges``, a rendezvous' ``goal`` (for every agent: only what
    it reads tells an agent where it is). ``rng`` is a numpy Generator seeded
    from the scenario's seed and the agent id: a stochastic controller stays
    deterministic, and the distributed run equal to the in-process run.
    """

    id: str
    index: int
    dynamics: str
    dt: float
    sensing_radius: float
    informed: bool
    task: Any
    rng: np.random.Generator = field(repr=False, compare=False)

    @staticmethod
    def rng_for(seed: int, agent_id: str) -> np.random.Generator:
        return np.random.default_rng([seed, _AGENT_STREAM, *agent_id.encode()])


class Controller:
    """Base class of every controller. Subclass it, declare ``Params`` (a pydantic model:
    subclass :class:`Params`), set ``dynamics`` if the law works for one kind only, and
    write ``step``."""

    Params: ClassVar[type[BaseModel]] = Params
    dynamics: ClassVar[tuple[str, ...]] = DYNAMICS

    def __init__(self, agent: AgentInfo, params: Any) -> None:
        self.agent = agent
        self.params = params

    def step(self, reading: Reading) -> Command:
        """The command for this tick's reading (called once per tick, in tick order)."""
        raise NotImplementedError(f"{type(self).__name__} does not define step(reading)")

    @classmethod
    def step_batch(cls, controllers: Sequence[Controller],
                   batch: Batch) -> list[Command] | tuple[np.ndarray, np.ndarray]:
        """The commands of several agents (``controllers[r]`` reads ``batch`` row r), in
        row order: a list of :class:`Command`, or the arrays (control (n, 2), phi (n,)).
        Override to vectorise; the default calls each agent's ``step``."""
        return [c.step(batch.reading(r)) for r, c in enumerate(controllers)]
