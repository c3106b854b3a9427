"""The world's state machine: sense, integrate, measure. Shared by the world service and
the in-process runner, so both produce the same trajectory bit for bit.

Tick k: :meth:`Simulation.readings` gives every agent's reading of state k;
:meth:`Simulation.step` takes the commands for tick k (one row per agent, in
agent order), integrates to state k+1, measures it and returns the events it
caused (formation or initial edges leaving the sensing radius, and coming back).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_core.errors import SimulationError
from tether_core.geometry import FloatArray, norms
from tether_core.graph import GraphMetrics
from tether_core.metrics import (
    MetricSeries,
    TaskError,
    min_obstacle_distance,
    min_pair_distance,
    summarize,
)
from tether_core.neighbours import NeighbourLists
from tether_core.reading import BatchReading, SensorReading
from tether_core.sensing import SensorModel
from tether_world.plantset import Plants

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Event = dict[str, Any]


def task_error_for(scenario: Scenario) -> TaskError:
    """The error measure of the scenario's task, with agent ids turned into indices."""
    task = scenario.task
    if task.kind == "formation":
        index = {a: k for k, a in enumerate(scenario.agent_ids)}
        edges = np.array([[index[a], index[b]] for a, b in task.edges], dtype=np.intp)
        offsets = np.array(
            [[task.shape[a][0] - task.shape[b][0], task.shape[a][1] - task.shape[b][1]]
             for a, b in task.edges],
            dtype=np.float64,
        )
        return TaskError("formation", edges.reshape(-1, 2), offsets.reshape(-1, 2))
    if task.kind == "rendezvous":
        return TaskError("rendezvous", goal=np.array(task.goal, dtype=np.float64),
                         goal_heading=task.goal_heading)
    return TaskError("free")


def tolerance_of(scenario: Scenario) -> float:
    """The task's convergence tolerance; NaN for a free task (no goal)."""
    return float(getattr(scenario.task, "tolerance", math.nan))


def sensor_model(scenario: Scenario) -> SensorModel:
    """The world's sensor model of a scenario (also replay's)."""
    informed = set(getattr(scenario.task, "informed", ()))
    return SensorModel(
        agent_ids=scenario.agent_ids,
        workspace_radius=scenario.world.workspace_radius,
        sensing_radius=scenario.world.sensing_radius,
        obstacles=np.array(scenario.world.obstacles, dtype=np.float64).reshape(-1, 2),
        informed=tuple(a in informed for a in scenario.agent_ids),
    )


class Simulation:
    """True state and history of one run."""

    def __init__(self, scenario: Scenario, history: bool = True) -> None:
        """``history``: keep every state and step in memory for :meth:`trajectory`;
        without it only the latest are kept (the world service, whose history is its
        tick log, so that its memory does not grow with the run). Starts the plants
        (an FMU's instances): :meth:`close` them when done."""
        self.scenario = scenario
        self.history = history
        self.agent_ids = scenario.agent_ids
        self.sensor = sensor_model(scenario)
        self.neighbours = NeighbourLists(self.sensor)
        self.plants = Plants(scenario)
        self.state_names = self.plants.names
        self.dt = scenario.time.dt
        self.ticks = scenario.time.ticks
        self.tick = 0
        # The whole state (N, S); pose is its x, y, theta (the same array without own state).
        self.state: FloatArray = scenario.start_states()
        self.pose: FloatArray = self._pose()
        keep = None if history else 1
        self.poses: deque[FloatArray] = deque([self.pose], maxlen=keep)
        self.states: deque[FloatArray] = deque([self.state] if self.has_own else [],
                                               maxlen=keep)
        self.controls: deque[FloatArray] = deque(maxlen=keep)
        self.phis: deque[FloatArray] = deque(maxlen=keep)
        self.task_error = task_error_for(scenario)
        self.series = MetricSeries()
        # Sent, delivered and dropped neighbour messages of the next state's row (set by
        # the lock-step loop, which routes them).
        self.message_counts = (0.0, 0.0, 0.0)
        # The neighbour messages in the current state's readings: (sender, recipient) arrays,
        # for whoever shows the state (the world publishes them with it).
        self.links: tuple[np.ndarray, np.ndarray] | None = None
        self.graph = GraphMetrics(self.n)
        self._scan()
        self.watched = self._watched_edges()
        self.edge_up = np.ones(len(self.watched), dtype=bool)
        self.broken_ever = np.zeros(len(self.watched), dtype=bool)
        self.measure()
        self.plants.start(self.state)

    @property
    def has_own(self) -> bool:
        """Whether some plant has state beyond x, y, theta."""
        return len(self.state_names) > 3

    def _pose(self) -> FloatArray:
        return np.ascontiguousarray(self.state[:, :3]) if self.has_own else self.state

    def close(self) -> None:
        """Close the plants (an FMU's instances); the state and history stay readable."""
        self.plants.close()

    @property
    def n(self) -> int:
        return len(self.agent_ids)

    @property
    def t(self) -> float:
        """Simulated time of the current state; k * dt, never accumulated."""
        return self.tick * self.dt

    @property
    def done(self) -> bool:
        return self.tick >= self.ticks

    def readings(self) -> list[SensorReading]:
        """Every agent's reading of the current state."""
        return self.read_batch().readings(self.agent_ids)

    def read_batch(self) -> BatchReading:
        """The same readings as one batch of flat arrays (for batched controllers)."""
        found = self._found
        batch = self.sensor.read_batch(self.tick, self.t, self.pose, pairs=found.pairs,
                                       obstacles=found.obstacles,
                                       neighbor_rel=found.neighbor_rel,
                                       obstacle_rel=found.obstacle_rel)
        if self.has_own:  # each agent's odometer: its own row only
            batch = batch.with_own(self.state_names[3:], self.state[:, 3:])
        return batch

    def step(self, control: FloatArray, phi: FloatArray | None = None) -> list[Event]:
        """Apply tick k's commands (N, 2) in agent order; return the events of state k+1."""
        self.advance(control, phi)
        return self.measure()

    def advance(self, control: FloatArray, phi: FloatArray | None = None) -> None:
        """Integrate to state k+1; :meth:`readings` is ready, :meth:`measure` is still due.

        The world service publishes the readings of k+1 before measuring it, so
        that the agents compute while the world measures.
        """
        if self.done:
            raise SimulationError(f"The run already has all its {self.ticks} ticks.")
        control = np.asarray(control, dtype=np.float64)
        if control.shape != (self.n, 2) or not np.all(np.isfinite(control)):
            raise SimulationError(
                f"Tick {self.tick}: the commands must be {self.n} finite pairs, got shape "
                f"{control.shape}."
            )
        self.state = self.plants.advance(self.state, control, self.dt, self.tick)
        self.pose = self._pose()
        self.controls.append(control)
        self.phis.append(np.full(self.n, np.nan) if phi is None else np.asarray(phi, float))
        self.poses.append(self.pose)
        if self.has_own:
            self.states.append(self.state)
        self.tick += 1
        self._scan()

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The current state's sensing pairs (i, j), i sees j, sorted by i then j."""
        return self._found.pairs

    @property
    def obstacle_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The current state's (agent, obstacle) pairs within R_s, sorted by agent."""
        return self._found.obstacles

    def _scan(self) -> None:
        """Who sees whom, and which obstacles, in the current state (once per state)."""
        positions = np.ascontiguousarray(self.pose[:, :2])
        self._found = self.neighbours.scan(positions)


    def _watched_edges(self) -> np.ndarray:
        """Formation edges, or for rendezvous the proximity edges at the start (i < j)."""
        if self.task_error.kind == "formation":
            return np.sort(self.task_error.edges, axis=1)
        pi, pj = self._found.pairs
        upper = pi < pj
        return np.stack([pi[upper], pj[upper]], axis=1).reshape(-1, 2)

    def measure(self) -> list[Event]:
        """Metrics and edge events of the current state (once per state)."""
        pos = self.pose[:, :2]
        pi, pj = self._found.pairs
        w = self.watched
        d = norms(pos[w[:, 1]] - pos[w[:, 0]]) if len(w) else np.zeros(0)
        up = d <= self.sensor.sensing_radius
        events: list[Event] = []
        for k in np.flatnonzero(up != self.edge_up):
            kind = "edge_break" if self.edge_up[k] else "edge_restore"
            a, b = self.agent_ids[w[k, 0]], self.agent_ids[w[k, 1]]
            events.append({"tick": self.tick, "t": self.t, "kind": kind, "agents": [a, b],
                           "distance": float(d[k])})
        self.edge_up = up
        self.broken_ever |= ~up
        heading = self.task_error.heading_errors(self.pose)
        connected = self.graph.connected(pi, pj)
        if self.tick % self.scenario.metrics.fiedler_every == 0:
            fiedler = self.graph.fiedler(pi, pj)
        else:
            fiedler = float("nan")
        self.series.append(
            fiedler=fiedler,
            connected=float(connected),
            # The nearest pair is among those within R_s, if there is any.
            min_pair_distance=(self._found.nearest if len(pi) else min_pair_distance(pos)),
            min_obstacle_distance=min_obstacle_distance(pos, self.sensor.obstacles,
                                                        self._found.obstacles),
            min_boundary_distance=float(self.sensor.workspace_radius - norms(pos).max()),
            error=self.task_error.error(self.pose),
            heading_error=float(np.abs(heading).max()) if len(heading) else 0.0,
            edges_broken=float(self.broken_ever.sum()),
            messages_sent=self.message_counts[0],
            messages_delivered=self.message_counts[1],
            messages_dropped=self.message_counts[2],
        )
        self.message_counts = (0.0, 0.0, 0.0)
        return events

    def trajectory(self) -> dict[str, np.ndarray]:
        """trajectory.npz's arrays (DESIGN.md), for the ticks run so far."""
        if not self.history:
            raise SimulationError("This simulation keeps no history; read its tick log.")
        t = np.arange(self.tick + 1, dtype=np.float64) * self.dt
        out = {
            "t": t,
            "pose": np.stack(self.poses),
            "control": np.stack(self.controls) if self.controls else np.zeros((0, self.n, 2)),
            "phi": np.stack(self.phis) if self.phis else np.zeros((0, self.n)),
            "agent_ids": np.array(self.agent_ids, dtype=str),
        }
        if self.has_own:  # plants with more than x, y, theta: the whole state too
            out.update(state=np.stack(self.states),
                       state_names=np.array(self.state_names, dtype=str))
        return out

    def metrics(self) -> dict[str, object]:
        """metrics.json's task quantities for the ticks run so far."""
        t = np.arange(self.tick + 1, dtype=np.float64) * self.dt
        tolerance = tolerance_of(self.scenario)
        heading = self.task_error.heading_errors(self.pose)
        return summarize(t, self.series.arrays(), heading, tolerance, self.task_error.kind)



@dataclass
class RunOutcome:
    """How a run ended ("completed", "interrupted", "stopped", ...), and its metrics.json."""

    status: str
    metrics: dict[str, Any]


def finish_metrics(sim: Simulation, wall: float, status: str, mode: str) -> dict[str, Any]:
    """metrics.json: the task quantities plus how the run went."""
    metrics = sim.metrics()
    metrics.update(
        status=status,
        mode=mode,
        scenario=sim.scenario.name,
        seed=sim.scenario.seed,
        agents=sim.n,
        wall_time_s=wall,
        ticks_per_s=sim.tick / wall if wall > 0 else 0.0,
        missed_deadlines=0,
    )
    return metrics
