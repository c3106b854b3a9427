"""Leader-follower with connectivity maintenance and seeded exploration noise, for single
integrators or unicycles.

The leaders are the task's informed agents (their sensor also reads their own position):
they drive to ``goal``. Everyone, leaders too, keeps the links it started with (its
neighbours closer than Delta = sensing_radius - margin at its first reading) through an
edge tension after Ji and Egerstedt (tether_examples.ji_egerstedt), keeps ``spacing``
from its neighbours, and adds a little exploration noise. Agent i's desired velocity is

    v_i = leader_gain (goal - p_i) [leaders only, at most leader_speed]
          + gain sum_{j linked, |p_ij| > rest} f(|p_ij|) (p_j - p_i) / |p_ij|
          - repulsion sum_{j closer than spacing} (spacing - |p_ij|) (p_j - p_i) / |p_ij|
          + noise * n_i,   n_i ~ N(0, I) from agent.rng

with f(d) = (d - rest)(2 Delta - d - rest) / (Delta - d)^2, the gradient of Ji and
Egerstedt's edge tension with a rest length, V = (d - rest)^2 / (Delta - d) (rest = 0
is their law): a link pulls not at all up to ``rest`` and without bound as it nears
Delta. A leader's rest length is ``leader_rest``, longer than its followers': the
tension is symmetric, so were it the same, the pull to the goal would be shared by the
whole group and the group's centroid would move at leader_speed / N. With it, the
followers follow, and a leader waits only for a follower that lags far behind. The sum is
limited to ``max_speed``; a unicycle drives it as v = v_i . (cos theta, sin theta),
w = heading_gain * wrap(atan2(v_i) - theta).

The noise comes from ``self.agent.rng``, the agent's own numpy Generator, seeded from
the scenario's seed and the agent's id: the run is random-looking yet the same every
time, and the distributed run equals the in-process run bit for bit. (``np.random`` or
``random`` would differ between runs and between processes.)

A plain ``step`` only: the default ``step_batch`` calls it agent by agent.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

import tether


class LeaderFollowerParams(tether.Params):
    goal: tuple[float, float] | None = Field(
        None, description="Where the leaders (the task's informed agents) go: [x, y] in m; "
        "required if there is a leader.")
    leader_gain: float = Field(0.5, gt=0, description="Gain of a leader's pull to the goal "
                               "(1/s).")
    leader_speed: float = Field(0.3, gt=0, description="A leader's speed to the goal at most "
                                "(m/s); below max_speed, so that the followers keep up.")
    gain: float = Field(0.5, gt=0, description="Gain of the edge tension that keeps links "
                        "(1/s).")
    rest: float = Field(1.0, ge=0, description="A follower's link shorter than this (m) does "
                        "not pull; below Delta.")
    leader_rest: float = Field(1.5, ge=0, description="A leader's rest length (m): its links "
                               "hold it back only beyond it, so that it leads; below Delta.")
    margin: float = Field(0.2, ge=0, description="Delta = sensing_radius - margin (m): links "
                          "are the neighbours closer than Delta at the first reading.")
    spacing: float = Field(0.6, ge=0, description="Neighbours closer than this (m) push "
                           "apart.")
    repulsion: float = Field(2.0, ge=0, description="Gain of that push (1/s).")
    noise: float = Field(0.05, ge=0, description="Standard deviation (m/s) of the "
                         "exploration noise added to each axis every tick, from agent.rng.")
    max_speed: float = Field(0.6, gt=0, description="Speed limit (m/s).")
    heading_gain: float = Field(2.0, gt=0, description="Unicycles: turn-rate gain k_w (1/s).")


def _limit(v: np.ndarray, vmax: float) -> np.ndarray:
    speed = math.hypot(v[0], v[1])
    return v * (vmax / speed) if speed > vmax else v


class LeaderFollower(tether.Controller[LeaderFollowerParams]):
    """Leader-follower: informed agents drive to a goal, everyone keeps its initial links by
    Ji and Egerstedt's edge tension and its spacing; seeded exploration noise from
    agent.rng."""

    def __init__(self, agent: tether.AgentInfo, params: LeaderFollowerParams) -> None:
        super().__init__(agent, params)
        self.delta = agent.sensing_radius - params.margin
        self.rest = params.leader_rest if agent.informed else params.rest
        if self.rest >= self.delta:
            raise ValueError(f"rest {self.rest} + margin {params.margin} must be below the "
                             f"sensing radius {agent.sensing_radius}")
        if agent.informed and params.goal is None:
            raise ValueError(f"{agent.id} is a leader (informed) and params.goal is not set")
        self.goal = np.array(params.goal if params.goal is not None else (0.0, 0.0))
        self.links: set[str] | None = None  # set at the first reading

    def step(self, reading: tether.Reading) -> tether.Command:
        p = self.params
        rel = reading.neighbor_rel
        d = np.sqrt((rel * rel).sum(axis=1))
        if self.links is None:
            self.links = {j for j, dj in zip(reading.neighbor_ids, d, strict=True)
                          if dj < self.delta}
        v = np.zeros(2)
        for j, r, dj in zip(reading.neighbor_ids, rel, d, strict=True):
            if j in self.links and dj > self.rest:
                gap = max(self.delta - dj, 1e-3 * self.delta)
                pull = (dj - self.rest) * (2 * self.delta - dj - self.rest) / (gap * gap)
                v += p.gain * pull / dj * r
            if 0 < dj < p.spacing:
                v -= p.repulsion * (p.spacing - dj) / dj * r
        if reading.position is not None:  # a leader: it knows where it is
            v += _limit(p.leader_gain * (self.goal - reading.position), p.leader_speed)
        v += p.noise * self.agent.rng.standard_normal(2)
        v = _limit(v, p.max_speed)
        if self.agent.dynamics == "single_integrator":
            return tether.Command(control=(v[0], v[1]), phi=float(len(self.links)))
        theta = reading.heading
        forward = v[0] * math.cos(theta) + v[1] * math.sin(theta)
        turn = 0.0
        if math.hypot(v[0], v[1]) > 1e-9:
            turn = p.heading_gain * math.remainder(math.atan2(v[1], v[0]) - theta, math.tau)
        return tether.Command(control=(forward, turn), phi=float(len(self.links)))
