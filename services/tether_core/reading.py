"""What an agent's sensor reads: one agent's :class:`SensorReading`, and many agents'
readings as flat arrays, :class:`BatchReading` (what a host of agents, or the in-process
runner, gets in one piece instead of one object per agent).

Agent ``r`` of a batch owns the rows ``starts[r]:starts[r + 1]`` of the
neighbour arrays and ``obstacle_starts[r]:obstacle_starts[r + 1]`` of the
obstacle array, and row ``r`` of the per-agent arrays; a controller that
works on a batch reads only its own agent's rows for that agent's answer, so
each agent still sees only its own reading. Neighbours are named by their
index in the scenario's agent order (the scenario fixes it for everyone).

The floats of a batch are the ones its :class:`SensorReading` objects hold, bit
for bit: :meth:`BatchReading.readings` and :func:`from_readings` convert both ways.

A reading also carries the neighbour messages that reached its agent (sender id ->
the message, packed as msgpack: the world routes bytes, and each controller decodes
its own copy, tether_agent.api); a batch holds them as ``message_starts`` into
``message_sender`` (scenario indices, ascending per agent) and ``message_payloads``.
And it carries the agent's own state beyond x, y, theta (its plant's velocities: an
odometer, tether_core.plants), name -> value; a batch as the columns ``own_names`` of
``own`` (NaN where a row's plant has no such state).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

IntArray = np.ndarray


@dataclass(frozen=True)
class SensorReading:
    """One agent's reading at one tick: plain floats, neighbours in agent order."""

    tick: int
    t: float
    neighbor_ids: tuple[str, ...]
    neighbor_rel: Sequence[Sequence[float]]  # (n, 2): p_j - p_i
    neighbor_heading: Sequence[float]  # (n,): wrap(theta_j - theta_i); 0 for single integrators
    obstacle_rel: Sequence[Sequence[float]]  # (m, 2): p_k - p_i
    boundary: Sequence[float]  # (2,): nearest boundary point - p_i
    heading: float  # own compass heading theta_i
    position: Sequence[float] | None = None  # (2,): own absolute position, informed only
    messages: Mapping[str, bytes] = field(default_factory=dict)  # sender id -> packed value
    own: Mapping[str, float] = field(default_factory=dict)  # own state beyond x, y, theta


@dataclass(frozen=True)
class BatchReading:
    """The readings of agents ``agents`` (scenario indices, ascending) at one tick."""

    tick: int
    t: float
    agents: IntArray  # (n,) intp
    starts: IntArray  # (n + 1,) intp, into the neighbour arrays
    neighbor: IntArray  # (E,) intp: scenario index of each neighbour, ascending per agent
    neighbor_rel: np.ndarray  # (E, 2): p_j - p_i
    neighbor_heading: np.ndarray  # (E,)
    obstacle_starts: IntArray  # (n + 1,)
    obstacle_rel: np.ndarray  # (M, 2): p_k - p_i
    boundary: np.ndarray  # (n, 2)
    heading: np.ndarray  # (n,)
    informed: np.ndarray  # (n,) bool
    position: np.ndarray  # (n, 2): own position for informed agents, 0 for the others
    # Neighbour messages, or None for none at all: agent r's are message_starts[r]:[r + 1].
    message_starts: IntArray | None = None  # (n + 1,) intp
    message_sender: IntArray | None = None  # (M,) intp: the sender's scenario index
    message_payloads: tuple[bytes, ...] = ()  # (M,): each packed as msgpack
    # The agents' own state beyond x, y, theta (an odometer), or None for plants with none:
    # own[r, j] is row r's state own_names[j], NaN where row r's plant has no such state.
    own_names: tuple[str, ...] = ()
    own: np.ndarray | None = None  # (n, K)

    @property
    def n(self) -> int:
        return len(self.agents)

    def with_own(self, names: Sequence[str], own: np.ndarray) -> BatchReading:
        """The batch with its agents' own state (``own`` (n, K), columns ``names``)."""
        return dataclasses.replace(self, own_names=tuple(names), own=own)

    def own_of(self, r: int) -> dict[str, float]:
        """Row r's own state: name -> value, for the states its plant has."""
        if self.own is None:
            return {}
        return {k: v for k, v in zip(self.own_names, self.own[r].tolist(), strict=True)
                if v == v}  # NaN: not a state of this agent's plant

    def with_messages(self, starts: IntArray, sender: IntArray,
                      payloads: Sequence[bytes]) -> BatchReading:
        """The batch with these messages (for every row, as ``starts`` says)."""
        return dataclasses.replace(self, message_starts=starts, message_sender=sender,
                                   message_payloads=tuple(payloads))

    def messages_of(self, r: int, agent_ids: Sequence[str]) -> dict[str, bytes]:
        """Row r's messages: sender id -> packed value, in agent order."""
        if self.message_starts is None or self.message_sender is None:
            return {}
        lo, hi = int(self.message_starts[r]), int(self.message_starts[r + 1])
        return {agent_ids[s]: self.message_payloads[m]
                for m, s in zip(range(lo, hi), self.message_sender[lo:hi].tolist(),
                                strict=True)}

    def rows(self, lo: int, hi: int) -> BatchReading:
        """Agents ``lo:hi`` of the batch (a host's contiguous share), re-based."""
        s, o = self.starts, self.obstacle_starts
        out = BatchReading(
            tick=self.tick, t=self.t, agents=self.agents[lo:hi],
            starts=s[lo : hi + 1] - s[lo], neighbor=self.neighbor[s[lo] : s[hi]],
            neighbor_rel=self.neighbor_rel[s[lo] : s[hi]],
            neighbor_heading=self.neighbor_heading[s[lo] : s[hi]],
            obstacle_starts=o[lo : hi + 1] - o[lo], obstacle_rel=self.obstacle_rel[o[lo] : o[hi]],
            boundary=self.boundary[lo:hi], heading=self.heading[lo:hi],
            informed=self.informed[lo:hi], position=self.position[lo:hi],
        )
        if self.own is not None:
            out = out.with_own(self.own_names, self.own[lo:hi])
        m = self.message_starts
        if m is None or self.message_sender is None:
            return out
        return out.with_messages(m[lo : hi + 1] - m[lo], self.message_sender[m[lo] : m[hi]],
                                 self.message_payloads[m[lo] : m[hi]])

    def without(self, cut: Sequence[int]) -> BatchReading:
        """The batch less the rows ``cut`` (agents that get no reading this tick)."""
        keep = np.setdiff1d(np.arange(self.n), np.asarray(cut, dtype=np.intp))
        s, o = self.starts, self.obstacle_starts
        e = _gather(s, keep)
        m = _gather(o, keep)
        out = BatchReading(
            tick=self.tick, t=self.t, agents=self.agents[keep],
            starts=_starts(np.diff(s)[keep]), neighbor=self.neighbor[e],
            neighbor_rel=self.neighbor_rel[e], neighbor_heading=self.neighbor_heading[e],
            obstacle_starts=_starts(np.diff(o)[keep]), obstacle_rel=self.obstacle_rel[m],
            boundary=self.boundary[keep], heading=self.heading[keep],
            informed=self.informed[keep], position=self.position[keep],
        )
        if self.own is not None:
            out = out.with_own(self.own_names, self.own[keep])
        ms = self.message_starts
        if ms is None or self.message_sender is None:
            return out
        g = _gather(ms, keep)
        return out.with_messages(_starts(np.diff(ms)[keep]), self.message_sender[g],
                                 [self.message_payloads[x] for x in g.tolist()])

    def readings(self, agent_ids: Sequence[str], messages: bool = True) -> list[SensorReading]:
        """One :class:`SensorReading` per agent (``agent_ids``: the scenario's ids);
        without their neighbour messages if ``messages`` is False (a law that reads none)."""
        ids = [agent_ids[j] for j in self.neighbor.tolist()]
        rel, heading = self.neighbor_rel.tolist(), self.neighbor_heading.tolist()
        obstacles = self.obstacle_rel.tolist()
        starts, ostarts = self.starts.tolist(), self.obstacle_starts.tolist()
        boundary, own, where = self.boundary.tolist(), self.heading.tolist(), self.position.tolist()
        informed = self.informed.tolist()
        out = []
        for r in range(self.n):
            lo, hi, olo, ohi = starts[r], starts[r + 1], ostarts[r], ostarts[r + 1]
            out.append(SensorReading(
                tick=self.tick, t=self.t, neighbor_ids=tuple(ids[lo:hi]),
                neighbor_rel=rel[lo:hi], neighbor_heading=heading[lo:hi],
                obstacle_rel=obstacles[olo:ohi], boundary=boundary[r], heading=own[r],
                position=where[r] if informed[r] else None,
                messages=self.messages_of(r, agent_ids) if messages else {},
                own=self.own_of(r)))
        return out


def from_readings(readings: Sequence[SensorReading], agents: Sequence[int],
                  index: dict[str, int]) -> BatchReading:
    """The batch of ``readings`` (agent ``agents[r]``'s is ``readings[r]``); ``index``
    maps agent ids to scenario indices."""
    counts = [len(r.neighbor_ids) for r in readings]
    ocounts = [len(r.obstacle_rel) for r in readings]
    first = readings[0] if readings else None
    batch = BatchReading(
        tick=first.tick if first else 0, t=first.t if first else 0.0,
        agents=np.asarray(agents, dtype=np.intp),
        starts=_starts(counts),
        neighbor=np.array([index[j] for r in readings for j in r.neighbor_ids], dtype=np.intp),
        neighbor_rel=_pairs([x for r in readings for x in r.neighbor_rel]),
        neighbor_heading=np.array([h for r in readings for h in r.neighbor_heading],
                                  dtype=np.float64),
        obstacle_starts=_starts(ocounts),
        obstacle_rel=_pairs([x for r in readings for x in r.obstacle_rel]),
        boundary=_pairs([r.boundary for r in readings]),
        heading=np.array([r.heading for r in readings], dtype=np.float64),
        informed=np.array([r.position is not None for r in readings], dtype=bool),
        position=_pairs([r.position if r.position is not None else (0.0, 0.0)
                         for r in readings]),
    )
    if any(r.own for r in readings):
        names = tuple(dict.fromkeys(k for r in readings for k in r.own))
        batch = batch.with_own(names, np.array(
            [[r.own.get(k, np.nan) for k in names] for r in readings], dtype=np.float64))
    if not any(r.messages for r in readings):
        return batch
    return batch.with_messages(
        _starts([len(r.messages) for r in readings]),
        np.array([index[s] for r in readings for s in r.messages], dtype=np.intp),
        [p for r in readings for p in r.messages.values()])


def _gather(starts: IntArray, rows: IntArray) -> IntArray:
    """The element indices of segments ``rows``, in order."""
    parts = [np.arange(starts[r], starts[r + 1]) for r in rows.tolist()]
    return np.concatenate(parts).astype(np.intp) if parts else np.zeros(0, dtype=np.intp)


def _starts(counts: Sequence[int] | IntArray) -> IntArray:
    out = np.zeros(len(counts) + 1, dtype=np.intp)
    np.cumsum(counts, out=out[1:])
    return out


def _pairs(rows: Sequence[Sequence[float]]) -> np.ndarray:
    return np.array(rows, dtype=np.float64).reshape(-1, 2)
