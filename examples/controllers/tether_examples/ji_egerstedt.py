"""Connectivity-preserving consensus rendezvous for single integrators, after M. Ji and
M. Egerstedt, "Distributed coordination control of multiagent systems while preserving
connectedness", IEEE Transactions on Robotics 23(4), 2007.

Each agent i runs

    u_i = -gain * sum_{j in N_i} w_ij (x_i - x_j),   w_ij = (2 Delta - |x_ij|) / (Delta - |x_ij|)^2,

the gradient of the edge tensions V_ij = |x_ij|^2 / (Delta - |x_ij|): an edge that
stretches towards Delta pulls ever harder, so no edge of the graph the agents start
with breaks (in continuous time; in discrete time the speed limit ``max_speed`` keeps
the steps small). N_i are the agent's *links*: every neighbour closer than Delta at its
first reading (the initial graph), and every neighbour that later comes closer than
Delta - hysteresis (Ji and Egerstedt add edges with a hysteresis, so that an edge is
never added where its tension is already infinite). A link is never dropped. Delta is
the sensing radius less ``margin``.

What an agent needs is only what its sensor reads (relative positions and the ids of
its neighbours) and its memory of its links: a controller of the public API may keep
state between ticks, since it is called once per tick, in tick order.

``step_batch`` is the same arithmetic on all the agents of a batch at once (one numpy
expression for every neighbour of every agent); ``step`` runs that very function on one
agent, so the two are equal bit for bit (tests/test_user_controllers.py checks it).
The per-agent sums add the neighbours one by one, left to right, in both.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Self

import numpy as np
from pydantic import Field

import tether

# A link stretched to Delta or beyond (possible after a discrete step) is weighted as if
# it were at Delta * (1 - GAP_FLOOR): a large finite pull instead of a division by zero.
GAP_FLOOR = 1e-3


class JiEgerstedtParams(tether.Params):
    gain: float = Field(1.0, gt=0, le=1e6, description="Gain of the consensus law (1/s).")
    margin: float = Field(
        0.2, ge=0, description="Delta = sensing_radius - margin (m): the length at which an "
        "edge's tension becomes infinite. Must be below the sensing radius.")
    hysteresis: float = Field(
        0.1, ge=0, description="After the first reading, a neighbour becomes a link when it "
        "comes closer than Delta - hysteresis (m).")
    max_speed: float | None = Field(
        1.0, gt=0, description="Speed limit (m/s) of the command, direction kept; null for "
        "none. Forward Euler needs it where an edge is near Delta.")
    tension: bool = Field(
        True, description="false: plain nearest-neighbour consensus (w_ij = 1 for every "
        "sensed neighbour), the law Ji and Egerstedt improve on; it may disconnect.")


class JiEgerstedt(tether.Controller[JiEgerstedtParams]):
    """Ji and Egerstedt's connectivity-preserving rendezvous: u_i = -gain sum_j w_ij (x_i -
    x_j) with the edge tension w_ij = (2 Delta - |x_ij|) / (Delta - |x_ij|)^2 over the links
    of the initial graph (Delta = sensing_radius - margin). phi is sum_j V_ij."""

    dynamics: ClassVar[tuple[str, ...]] = ("single_integrator",)

    def __init__(self, agent: tether.AgentInfo, params: JiEgerstedtParams) -> None:
        super().__init__(agent, params)
        self.delta = agent.sensing_radius - params.margin
        if self.delta <= params.hysteresis:
            raise ValueError(f"margin {params.margin} + hysteresis {params.hysteresis} must be "
                             f"below the sensing radius {agent.sensing_radius}")
        self.links: set[str] = set()
        self._first = True

    def link(self, ids: Sequence[str], distance: np.ndarray) -> list[bool]:
        """Which of these neighbours are links (updating the links with this reading)."""
        p = self.params
        if not p.tension:
            return [True] * len(ids)
        reach = self.delta if self._first else self.delta - p.hysteresis
        self._first = False
        for j, d in zip(ids, distance.tolist(), strict=True):
            if d < reach:
                self.links.add(j)
        return [j in self.links for j in ids]

    def step(self, reading: tether.Reading) -> tether.Command:
        k = len(reading.neighbor_ids)
        control, phi = _commands([self], [reading.neighbor_ids], reading.neighbor_rel,
                                 np.array([0, k]))
        return tether.Command(control=(control[0, 0], control[0, 1]), phi=phi[0])

    @classmethod
    def step_batch(cls, controllers: Sequence[Self],
                   batch: tether.Batch) -> tuple[np.ndarray, np.ndarray]:
        ids = [batch.agent_ids[j] for j in batch.neighbor.tolist()]
        starts = batch.starts.tolist()
        per_agent = [ids[starts[r]:starts[r + 1]] for r in range(len(batch))]
        return _commands(controllers, per_agent, batch.neighbor_rel, batch.starts)


def _commands(agents: Sequence[JiEgerstedt], ids: Sequence[Sequence[str]],
              rel: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The commands (n, 2) and phi (n,) of n agents; agent r's neighbours are the rows
    starts[r]:starts[r + 1] of ``rel`` (p_j - p_i), named ``ids[r]``."""
    counts = np.diff(starts)
    x, y = rel[:, 0], rel[:, 1]
    d = np.sqrt(x * x + y * y)
    linked = np.zeros(len(d), dtype=bool)
    for c, lo, hi, names in zip(agents, starts[:-1].tolist(), starts[1:].tolist(), ids,
                                strict=True):
        linked[lo:hi] = c.link(names, d[lo:hi])
    # Each agent's own parameters, repeated over its neighbours (a batch may mix params).
    delta = np.repeat([c.delta for c in agents], counts)
    gain = np.repeat([c.params.gain for c in agents], counts)
    tension = np.repeat([c.params.tension for c in agents], counts).astype(bool)
    gap = np.maximum(delta - d, GAP_FLOOR * delta)
    w = np.where(tension, (2.0 * delta - d) / (gap * gap), 1.0)
    v = np.where(tension, d * d / gap, d * d)
    w = np.where(linked, gain * w, 0.0)
    v = np.where(linked, v, 0.0)
    control = _segment_sums(w[:, None] * rel, starts)  # -sum w (x_i - x_j) = sum w rel
    phi = _segment_sums(v, starts)
    vmax = np.array([np.inf if c.params.max_speed is None else c.params.max_speed
                     for c in agents])
    speed = np.sqrt(control[:, 0] * control[:, 0] + control[:, 1] * control[:, 1])
    scale = np.where(speed > vmax, vmax / np.maximum(speed, 1e-300), 1.0)
    return control * scale[:, None], phi


def _segment_sums(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per agent, the sum of its rows of ``values``, added one by one from the first (the
    same additions in the same order however many agents there are)."""
    counts = np.diff(starts)
    out = np.zeros((len(counts), *values.shape[1:]))
    for s in range(int(counts.max(initial=0))):
        rows = np.flatnonzero(counts > s)
        out[rows] += values[starts[rows] + s]
    return out
