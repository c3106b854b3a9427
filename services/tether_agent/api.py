"""The controller API that users program against (re-exported by ``import tether``).

A controller is a class: Tether builds one instance per agent,
``Cls(agent: AgentInfo, params: Cls.Params)``, and calls ``step(reading)`` once
per tick with what that agent's own sensor read; ``step`` returns a
:class:`Command`. The same instance serves the whole run, so it may keep
memory between ticks. ``step_batch`` (a class method) answers several agents
of one agent host at once; its default calls ``step`` agent by agent, and a
law may override it to vectorise (the results must be the same).

``Controller`` is generic in its params, so that a type checker knows
``self.params``: ``class Law(tether.Controller["Law.Params"])`` with a nested
``Params``, or ``class Law(tether.Controller[LawParams])`` with a class defined
before it (then ``Law.Params`` is set to it). A plain ``tether.Controller``
works too; its ``self.params`` is then a ``tether.Params`` to the checker.

A controller must not read the wall clock or global random state (``time``,
``random``, ``np.random``): the in-process reference run and the distributed
run must give the same trajectory bit for bit, and only what an agent reads
and its own ``agent.rng`` are the same in both.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Generic, Self, get_args

import numpy as np
from pydantic import BaseModel
from typing_extensions import TypeVar

from tether_bus.codec import unpack_message
from tether_core.params import Params as Params
from tether_core.plants import UNBOUNDED
from tether_core.reading import BatchReading, SensorReading

if TYPE_CHECKING:
    from tether_schemas.scenario import FormationTask, FreeTask, RendezvousTask

DYNAMICS = ("single_integrator", "unicycle")  # a controller's default: the paper's plants
_AGENT_STREAM = 0xA6E7  # the agents' rng streams, apart from the world's fault streams


P = TypeVar("P", bound=Params, default=Params)


# -- value semantics for frozen records that hold arrays ---------------------------------


def _key(value: Any) -> Any:
    """What equality and hashing compare: arrays by shape and values (-0.0 as 0.0, every
    NaN alike), sequences item by item, everything else as it is."""
    if isinstance(value, np.ndarray):
        a = np.asarray(value, dtype=np.float64) + 0.0  # -0.0 + 0.0 is 0.0
        a = np.where(np.isnan(a), np.nan, a)
        return ("array", a.shape, a.tobytes())
    if isinstance(value, list | tuple):
        return tuple(_key(v) for v in value)
    if isinstance(value, Mapping):
        return ("map", tuple((k, _key(v)) for k, v in value.items()))
    if isinstance(value, float):
        return ("nan",) if value != value else value + 0.0
    return value


class _ValueRecord:
    """Equality and hash by value for the frozen dataclasses below, whose array fields
    would make dataclasses' own ``==`` raise ("truth value of an array is ambiguous")."""

    def _keys(self) -> tuple[Any, ...]:
        return tuple(_key(getattr(self, f.name)) for f in fields(self)  # type: ignore[arg-type]
                     if f.compare)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        assert isinstance(other, _ValueRecord)
        return self._keys() == other._keys()

    def __hash__(self) -> int:
        return hash(self._keys())


def _frozen(a: Any, shape: tuple[int, ...]) -> np.ndarray:
    out = np.array(a, dtype=np.float64).reshape(shape)
    out.flags.writeable = False
    return out


def _view(a: np.ndarray) -> np.ndarray:
    out = a.view()
    out.flags.writeable = False
    return out


NO_MESSAGES: Mapping[str, Any] = MappingProxyType({})
NO_OWN: Mapping[str, float] = MappingProxyType({})


def _own(own: Mapping[str, float]) -> Mapping[str, float]:
    """The agent's own state as a read-only mapping of Python floats."""
    return MappingProxyType({k: float(v) for k, v in own.items()}) if own else NO_OWN


def _decoded(packed: Mapping[str, bytes]) -> Mapping[str, Any]:
    """Routed messages as this reader's own values (decoded for it alone: no controller
    can change what another one reads), read-only."""
    if not packed:
        return NO_MESSAGES
    return MappingProxyType({s: unpack_message(b) for s, b in packed.items()})


@dataclass(frozen=True, eq=False)
class Reading(_ValueRecord):
    """What one agent's range sensor read of state k (DESIGN.md): local information only.

    ``neighbor_rel[j]`` is p_j - p_i of neighbour ``neighbor_ids[j]`` (m), within the
    sensing radius, in the scenario's agent order; ``neighbor_heading[j]`` is
    wrap(theta_j - theta_i) (0 for single integrators); ``obstacle_rel`` are the
    obstacles in range, p_k - p_i; ``boundary`` is the nearest point of the
    workspace boundary minus p_i; ``heading`` the agent's own compass heading;
    ``position`` its own absolute position, for informed agents only (else None);
    ``messages`` what the agents within ``network.comm_radius`` broadcast with their
    commands of tick k-1 (sender id -> value, in agent order; empty when none arrived);
    ``own`` the agent's own state beyond x, y, theta, its plant's (an odometer: a double
    integrator's ``{"vx": ..., "vy": ...}``; empty for the paper's plants), read-only.
    Arrays are float64 and read-only. Two readings are equal when every field is
    (arrays: same shape and values); a reading is hashable.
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
    messages: Mapping[str, Any] = field(default_factory=lambda: NO_MESSAGES)  # tick k-1 sent
    own: Mapping[str, float] = field(default_factory=lambda: NO_OWN)  # e.g. {"vx": .., "vy": ..}

    @classmethod
    def of(cls, r: SensorReading) -> Reading:
        """The public reading of the sensor's (the same float64s)."""
        return cls(tick=r.tick, t=r.t, neighbor_ids=tuple(r.neighbor_ids),
                   neighbor_rel=_frozen(r.neighbor_rel, (-1, 2)),
                   neighbor_heading=_frozen(r.neighbor_heading, (-1,)),
                   obstacle_rel=_frozen(r.obstacle_rel, (-1, 2)),
                   boundary=_frozen(r.boundary, (2,)), heading=float(r.heading),
                   position=None if r.position is None else _frozen(r.position, (2,)),
                   messages=_decoded(r.messages), own=_own(r.own))

    def sensor_reading(self) -> SensorReading:
        """Back to plain floats, for the laws written on lists (tether_core)."""
        return SensorReading(
            tick=self.tick, t=self.t, neighbor_ids=self.neighbor_ids,
            neighbor_rel=self.neighbor_rel.tolist(),
            neighbor_heading=self.neighbor_heading.tolist(),
            obstacle_rel=self.obstacle_rel.tolist(), boundary=self.boundary.tolist(),
            heading=self.heading,
            position=None if self.position is None else self.position.tolist(),
            own=dict(self.own))


class Batch:
    """The readings of several agents of one host at one tick, as flat read-only arrays,
    for :meth:`Controller.step_batch`. Row r is agent ``agents[r]``'s (a scenario index).

    Per row (n rows): ``agents`` (n,), ``boundary`` (n, 2), ``heading`` (n,),
    ``informed`` (n,) bool and ``position`` (n, 2) (zeros for agents that are not
    informed). Neighbours: row r's are entries ``starts[r]:starts[r + 1]`` (``starts``
    (n + 1,)) of ``neighbor`` (E,) (their scenario indices, ascending), ``neighbor_rel``
    (E, 2) and ``neighbor_heading`` (E,). Obstacles: ``obstacle_starts`` (n + 1,) into
    ``obstacle_rel`` (M, 2). ``agent_ids`` names the scenario's agents (``agent_ids[j]``
    of neighbour index j); ``reading(r)`` is row r as a :class:`Reading`, and
    ``messages(r)`` its neighbour messages (sender id -> value). Own state: ``own``
    (n, K) in the columns ``own_names`` (NaN where a row's plant lacks one).
    """

    __slots__ = ("_data", "agent_ids")

    def __init__(self, data: BatchReading, agent_ids: Sequence[str]) -> None:
        self._data = data
        self.agent_ids: Sequence[str] = agent_ids

    @property
    def tick(self) -> int:
        """The state k the rows were read of."""
        return self._data.tick

    @property
    def t(self) -> float:
        """Its time, k dt."""
        return self._data.t

    @property
    def agents(self) -> np.ndarray:
        return _view(self._data.agents)

    @property
    def starts(self) -> np.ndarray:
        return _view(self._data.starts)

    @property
    def neighbor(self) -> np.ndarray:
        return _view(self._data.neighbor)

    @property
    def neighbor_rel(self) -> np.ndarray:
        return _view(self._data.neighbor_rel)

    @property
    def neighbor_heading(self) -> np.ndarray:
        return _view(self._data.neighbor_heading)

    @property
    def obstacle_starts(self) -> np.ndarray:
        return _view(self._data.obstacle_starts)

    @property
    def obstacle_rel(self) -> np.ndarray:
        return _view(self._data.obstacle_rel)

    @property
    def boundary(self) -> np.ndarray:
        return _view(self._data.boundary)

    @property
    def heading(self) -> np.ndarray:
        return _view(self._data.heading)

    @property
    def informed(self) -> np.ndarray:
        return _view(self._data.informed)

    @property
    def position(self) -> np.ndarray:
        return _view(self._data.position)

    @property
    def own_names(self) -> tuple[str, ...]:
        """The columns of :attr:`own`."""
        return self._data.own_names

    @property
    def own(self) -> np.ndarray:
        """(n, K): each row's own state (its plant's beyond x, y, theta), in the columns
        :attr:`own_names`; NaN where a row's plant has no such state; (n, 0) for none."""
        own = self._data.own
        return _view(own) if own is not None else np.zeros((self._data.n, 0))

    def __len__(self) -> int:
        return self._data.n

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Batch):
            return NotImplemented
        return (list(self.agent_ids) == list(other.agent_ids)
                and [self.reading(r) for r in range(len(self))]
                == [other.reading(r) for r in range(len(other))])

    def __hash__(self) -> int:
        return hash(tuple(self.reading(r) for r in range(len(self))))

    def __repr__(self) -> str:
        return f"Batch(tick={self.tick}, agents={self._data.agents.tolist()})"

    def reading(self, r: int) -> Reading:
        """Row r as one agent's :class:`Reading` (read-only views of the batch's arrays)."""
        b = self._data
        lo, hi = int(b.starts[r]), int(b.starts[r + 1])
        olo, ohi = int(b.obstacle_starts[r]), int(b.obstacle_starts[r + 1])
        return Reading(
            tick=b.tick, t=b.t,
            neighbor_ids=tuple(self.agent_ids[j] for j in b.neighbor[lo:hi].tolist()),
            neighbor_rel=_view(b.neighbor_rel[lo:hi]),
            neighbor_heading=_view(b.neighbor_heading[lo:hi]),
            obstacle_rel=_view(b.obstacle_rel[olo:ohi]), boundary=_view(b.boundary[r]),
            heading=float(b.heading[r]),
            position=_view(b.position[r]) if b.informed[r] else None,
            messages=self.messages(r), own=_own(b.own_of(r)))

    def messages(self, r: int) -> Mapping[str, Any]:
        """Row r's neighbour messages (sender id -> value, in agent order), decoded for
        that agent alone."""
        return _decoded(self._data.messages_of(r, self.agent_ids))

    def take(self, rows: Sequence[int]) -> Batch:
        """The batch of rows ``rows`` only (ascending)."""
        cut = sorted(set(range(len(self))) - set(rows))
        return Batch(self._data.without(cut) if cut else self._data, self.agent_ids)


def batch_data(batch: Batch) -> BatchReading:
    """The sensor's flat arrays behind a batch (for Tether's own laws, not for users)."""
    return batch._data


@dataclass(frozen=True, eq=False)
class Command(_ValueRecord):
    """An agent's answer to one reading: ``control`` is [ux, uy] (single integrator) or
    [v, w] (unicycle); ``phi`` an optional diagnostic (the paper's phi_i); ``message``, if
    not None, a value broadcast to every agent within ``network.comm_radius`` (a msgpack
    value: None, bool, int, float, str, bytes, lists, maps with str keys; at most
    ``network.max_message_bytes`` packed), which they read with their next reading.

    Not validated here: a command that is not two finite numbers is dropped by the
    world (counted, an event), as a malformed command on the bus is; a message that is
    too large or no msgpack value is dropped (a ``message_error`` event) and the command
    applies. Two commands are equal when their controls are the same numbers (a tuple
    and an array alike) and their phi and message too: ``law.step(r) ==
    tether.Command(control=(0.0, 0.0))`` works in a test.
    """

    control: tuple[float, float] | Sequence[float] | np.ndarray
    phi: float = 0.0
    message: Any = None

    def _keys(self) -> tuple[Any, ...]:
        try:
            control = np.asarray(self.control, dtype=np.float64)
        except (TypeError, ValueError):  # not numbers: compared as it is
            return (_key(self.control), _key(self.phi), _key(self.message))
        return (_key(control), _key(self.phi), _key(self.message))


@dataclass(frozen=True)
class AgentInfo:
    """What an agent knows of itself and its task before the first reading.

    ``task`` is the scenario's validated task section (read-only): a
    :class:`~tether_schemas.scenario.FormationTask`'s ``shape`` and ``edges``, a
    :class:`~tether_schemas.scenario.RendezvousTask`'s ``goal``, a ``FreeTask``'s
    ``informed`` (for every agent: only what it reads tells an agent where it is);
    ``tether.FormationTask`` and the others, for ``isinstance``. ``rng`` is a numpy
    Generator seeded from the scenario's seed and the agent id: a stochastic controller
    stays deterministic, and the distributed run equal to the in-process run.
    ``dynamics`` is the kind of the agent's plant (``single_integrator``, ``unicycle``,
    ``double_integrator``, a user's), ``own`` the names its readings' ``own`` holds,
    ``bounds`` the plant's limits on the two controls.
    """

    id: str
    index: int
    dynamics: str
    dt: float
    sensing_radius: float
    informed: bool
    task: FormationTask | RendezvousTask | FreeTask | None
    rng: np.random.Generator = field(repr=False, compare=False)
    #: The names of reading.own (the plant's state beyond x, y, theta).
    own: tuple[str, ...] = ()
    #: The plant's saturation of each control, ((lo, hi), (lo, hi)): commands beyond it are
    #: clipped by the plant.
    bounds: tuple[tuple[float, float], tuple[float, float]] = UNBOUNDED

    @staticmethod
    def rng_for(seed: int, agent_id: str) -> np.random.Generator:
        return np.random.default_rng([seed, _AGENT_STREAM, *agent_id.encode()])


# What step_batch may return: commands, or arrays (control, phi), or arrays and messages.
BatchAnswer = (list[Command] | tuple[np.ndarray, np.ndarray]
               | tuple[np.ndarray, np.ndarray, Sequence[Any]])


class Controller(Generic[P]):
    """Base of every controller. Subclass it, declare ``Params`` (a pydantic model:
    subclass :class:`Params`), set ``dynamics`` if the law works for one kind only and
    ``tasks`` if it needs a kind of task, and write ``step``."""

    #: The params model; ``tether validate`` checks the scenario's params against it.
    Params: ClassVar[type[BaseModel]] = Params
    #: The agent kinds the law is for; an agent of another kind is refused by validation.
    dynamics: ClassVar[tuple[str, ...]] = DYNAMICS
    #: The task kinds the law needs (e.g. ``("formation",)``); None: any task.
    tasks: ClassVar[tuple[str, ...] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        given = [a for b in getattr(cls, "__orig_bases__", ()) for a in get_args(b)
                 if isinstance(a, type) and issubclass(a, BaseModel)]
        if given and "Params" not in cls.__dict__:
            cls.Params = given[0]  # Controller[LawParams]: its Params is LawParams
        elif given and not issubclass(cls.Params, given[0]):
            raise TypeError(f"{cls.__name__}.Params is {cls.Params.__name__}, but the class "
                            f"is declared a Controller[{given[0].__name__}]")

    def __init__(self, agent: AgentInfo, params: P) -> None:
        self.agent = agent
        self.params: P = params

    def step(self, reading: Reading) -> Command:
        """The command for this tick's reading (called once per tick, in tick order)."""
        raise NotImplementedError(f"{type(self).__name__} does not define step(reading)")

    @classmethod
    def step_batch(cls, controllers: Sequence[Self], batch: Batch) -> BatchAnswer:
        """The commands of several agents (``controllers[r]`` reads ``batch`` row r), in
        row order: a list of :class:`Command`, or the arrays (control (n, 2), phi (n,)),
        or those and the messages (a sequence of n values, None for no message).
        Override to vectorise; the default calls each agent's ``step``.

        If it raises, or returns a list of another length, every agent of the batch
        answers the tick without a command (a controller error, or an invalid command):
        Tether never calls ``step`` after ``step_batch`` in one tick, so no controller's
        memory is updated twice for a tick."""
        return [c.step(batch.reading(r)) for r, c in enumerate(controllers)]
