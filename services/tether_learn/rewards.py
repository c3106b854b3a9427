"""Rewards and terminations of the environment, from the true states of the simulation
(a reward may know what no agent senses: it is for training only, and no policy reads it).

The default reward of agent i for the step from state k to k+1, per task kind, with the
weights of :class:`Reward`:

* **formation**: ``progress * (E_i[k] - E_i[k+1])``, E_i the sum over i's desired edges
  of the squared error |p_i - p_j - c_ij|^2; ``- contact`` if i is in contact at k+1
  (within ``contact_distance`` of another agent, an obstacle or the boundary, or
  outside the workspace); ``- edge_lost`` for each of i's desired edges that left the
  sensing radius in this step;
* **rendezvous**: for an informed robot ``progress * (|p_i[k] - p*| - |p_i[k+1] - p*|)``;
  for the others ``neighbors * (mean_j |p_j[k] - p_i[k]| - mean_j |p_j[k+1] - p_i[k+1]|)``
  over the neighbours j it sensed at k; ``- contact`` (the obstacles and the boundary
  only: robots that meet are the goal); ``- edge_lost`` per initial proximity edge of
  i's that broke in this step;
* **free**: 0 (there is no goal: bring your own).

A reward of your own is a function ``reward(prev, now, agent_id) -> float`` of two
:class:`State` objects.

Terminations (``terminate_on``) end the episode for every agent: ``contact`` (any agent
in contact), ``disconnected`` (the proximity graph is not connected), ``edge_lost`` (a
desired edge, or an initial edge for rendezvous and free tasks, is out of range).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tether_core.geometry import norms
from tether_world.simulation import Simulation

Termination = Literal["contact", "disconnected", "edge_lost"]
TERMINATIONS: tuple[Termination, ...] = ("contact", "disconnected", "edge_lost")


def check_terminations(terminate_on: Iterable[str]) -> frozenset[str]:
    if isinstance(terminate_on, str):
        raise ValueError("terminate_on is a list of names, e.g. ['contact']")
    out = frozenset(terminate_on)
    unknown = out - set(TERMINATIONS)
    if unknown:
        raise ValueError(f"terminate_on: {', '.join(sorted(unknown))} is not one of "
                         f"{', '.join(TERMINATIONS)}")
    return out


class Reward(BaseModel):
    """The weights of the default rewards (the module's docstring has the terms)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    progress: float = Field(default=1.0, description="Per metre of progress: of the "
                            "agent's edge errors (formation), toward p* (informed robots).")
    neighbors: float = Field(default=1.0, description="Per metre of progress toward the "
                             "sensed neighbours (rendezvous followers).")
    contact: float = Field(default=10.0, description="Subtracted when the agent is in contact.")
    edge_lost: float = Field(default=5.0, description="Subtracted per own edge that left "
                             "the sensing radius in the step.")
    contact_distance: float = Field(default=0.05, ge=0, description="An agent this close "
                                    "(m) to another, an obstacle or the boundary is in "
                                    "contact.")


@dataclass(frozen=True)
class State:
    """One state of an episode as the world knows it."""

    tick: int
    t: float
    agent_ids: tuple[str, ...]
    pose: np.ndarray  # (N, 3): x, y, theta
    pairs: tuple[np.ndarray, np.ndarray]  # (i, j): i senses j, both ways
    connected: bool  # the proximity graph
    edges: np.ndarray  # (W, 2): the watched edges (desired, or initial proximity edges)
    edges_up: np.ndarray  # (W,) bool: within the sensing radius
    contact: np.ndarray  # (N,) bool
    edge_error: np.ndarray  # (N,): a formation's E_i (zeros for other tasks)
    state_names: tuple[str, ...] = ("x", "y", "theta")  # the columns of state
    state: np.ndarray | None = None  # (N, S): every plant's whole state (vx, vy, ...)


UserReward = Callable[[State, State, str], float]


class Rewarder:
    """The rewards and terminations of one episode's simulation."""

    def __init__(self, sim: Simulation, weights: Reward | UserReward,
                 terminate_on: Iterable[str]) -> None:
        self.sim = sim
        self.kind = sim.task_error.kind
        self.weights = weights
        self.terminate_on = check_terminations(terminate_on)
        informed = set(getattr(sim.scenario.task, "informed", ()))
        self.informed = np.array([a in informed for a in sim.agent_ids])
        self.distance = weights.contact_distance if isinstance(weights, Reward) else 0.05

    def state(self) -> State:
        sim = self.sim
        return State(tick=sim.tick, t=sim.t, agent_ids=sim.agent_ids, pose=sim.pose,
                     pairs=sim.pairs, connected=bool(sim.series.rows["connected"][-1]),
                     edges=sim.watched, edges_up=sim.edge_up.copy(),
                     contact=self._contact(), edge_error=self._edge_errors(sim.pose),
                     state_names=tuple(sim.state_names), state=sim.state)

    def _contact(self) -> np.ndarray:
        sim, d = self.sim, self.distance
        pos = sim.pose[:, :2]
        out = sim.sensor.workspace_radius - norms(pos) <= d
        rows = sim.series.rows  # the state's nearest distances, measured already
        pairs = rows["min_pair_distance"][-1] <= d
        if self.kind != "rendezvous" and pairs:
            pi, pj = sim.pairs
            upper = pi < pj  # (the pairs come both ways)
            pi, pj = pi[upper], pj[upper]
            close = norms(pos[pj] - pos[pi]) <= d
            out[pi[close]] = True
            out[pj[close]] = True
        agent, k = sim.obstacle_pairs
        if len(agent) and rows["min_obstacle_distance"][-1] <= d:
            close = norms(sim.sensor.obstacles[k] - pos[agent]) <= d
            out[agent[close]] = True
        return out

    def rewards(self, prev: State, now: State) -> np.ndarray:
        """Every agent's reward for the step from ``prev`` to ``now`` (N,)."""
        if not isinstance(self.weights, Reward):
            fn = self.weights
            return np.array([float(fn(prev, now, a)) for a in now.agent_ids])
        n = len(now.agent_ids)
        if self.kind == "free":
            return np.zeros(n)
        w = self.weights
        if self.kind == "formation":
            out = w.progress * (prev.edge_error - now.edge_error)
        else:
            out = np.where(self.informed, w.progress * self._goal_progress(prev, now),
                           w.neighbors * _neighbour_progress(prev, now))
        out = out - w.contact * now.contact
        lost = prev.edges_up & ~now.edges_up
        if lost.any():
            ends = now.edges[lost].ravel()
            out = out - w.edge_lost * np.bincount(ends, minlength=n)
        return np.asarray(out, dtype=np.float64)

    def terminated(self, now: State) -> bool:
        on = self.terminate_on
        return bool(("contact" in on and now.contact.any())
                    or ("disconnected" in on and not now.connected)
                    or ("edge_lost" in on and not now.edges_up.all()))

    def _edge_errors(self, pose: np.ndarray) -> np.ndarray:
        task = self.sim.task_error
        if self.kind != "formation":
            return np.zeros(len(pose))
        e = pose[task.edges[:, 0], :2] - pose[task.edges[:, 1], :2] - task.offsets
        e2 = (e * e).sum(axis=1)
        n = len(pose)
        return (np.bincount(task.edges[:, 0], e2, minlength=n)
                + np.bincount(task.edges[:, 1], e2, minlength=n))

    def _goal_progress(self, prev: State, now: State) -> np.ndarray:
        goal = self.sim.task_error.goal
        return norms(prev.pose[:, :2] - goal) - norms(now.pose[:, :2] - goal)


def _neighbour_progress(prev: State, now: State) -> np.ndarray:
    """Per agent, the decrease of its mean distance to the neighbours it sensed at prev."""
    pi, pj = prev.pairs
    n = len(prev.pose)
    count = np.bincount(pi, minlength=n)
    before = np.bincount(pi, norms(prev.pose[pj, :2] - prev.pose[pi, :2]), minlength=n)
    after = np.bincount(pi, norms(now.pose[pj, :2] - now.pose[pi, :2]), minlength=n)
    return np.asarray(np.divide(before - after, count, out=np.zeros(n), where=count > 0))
