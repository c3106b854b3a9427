"""Formation control of double integrators with a damped consensus law:

    u_i = -k_p sum_{j in N_i^f} (p_i - p_j - c_ij) - k_d v_i,

the textbook second-order formation law (e.g. W. Ren, "Consensus strategies for
cooperative control of vehicle formations", IET Control Theory & Applications 1(2),
2007): a spring along every desired edge (c_ij = shape[i] - shape[j]) and a damper on
the agent's own velocity. With an undirected desired graph that is connected and
k_p, k_d > 0, p - c converges to a common point and v to 0 (every mode of the graph
Laplacian L, eigenvalue lambda > 0, has s^2 + k_d s + k_p lambda = 0, stable; the common
mode drifts with the mean of the start velocities and stops under the damping).

What an agent reads: the relative positions of its desired neighbours within sensing
range (its sensor), and its own velocity (``reading.own``: the plant's odometer, not a
position). A desired neighbour that is out of range pulls nothing that tick; the
scenario's desired edges start within range (the formation task's initial graph).
``phi`` is the agent's own share of the formation error, sum_j |p_i - p_j - c_ij|^2.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

import tether


class DampedFormationParams(tether.Params):
    k_p: float = Field(1.0, gt=0, le=1e6, description="Spring gain on every desired edge "
                       "(1/s^2).")
    k_d: float = Field(2.0, gt=0, le=1e6, description="Damping gain on the own velocity "
                       "(1/s).")
    max_accel: float | None = Field(None, gt=0, description="Clip the command's norm to "
                                    "this (m/s^2), direction kept; null for none.")


class DampedFormation(tether.Controller[DampedFormationParams]):
    """Damped consensus formation of double integrators: u_i = -k_p sum_j (p_i - p_j -
    c_ij) - k_d v_i over the desired neighbours in range; v_i from reading.own."""

    dynamics: ClassVar[tuple[str, ...]] = ("double_integrator", "drag-point")
    tasks: ClassVar[tuple[str, ...] | None] = ("formation",)

    def __init__(self, agent: tether.AgentInfo, params: DampedFormationParams) -> None:
        super().__init__(agent, params)
        task = agent.task
        assert isinstance(task, tether.FormationTask)  # tasks = ("formation",)
        me = np.array(task.shape[agent.id])
        self.offsets: dict[str, np.ndarray] = {}  # c_ij = shape[i] - shape[j], by j's id
        for a, b in task.edges:
            if agent.id in (a, b):
                j = b if a == agent.id else a
                self.offsets[j] = me - np.array(task.shape[j])

    def step(self, reading: tether.Reading) -> tether.Command:
        p = self.params
        error, squared = np.zeros(2), 0.0
        for j, rel in zip(reading.neighbor_ids, reading.neighbor_rel, strict=True):
            c = self.offsets.get(j)
            if c is not None:
                e = -rel - c  # p_i - p_j - c_ij, with rel = p_j - p_i
                error += e
                squared += float(e @ e)
        v = np.array([reading.own["vx"], reading.own["vy"]])
        u = -p.k_p * error - p.k_d * v
        norm = float(np.hypot(u[0], u[1]))
        if p.max_accel is not None and norm > p.max_accel:
            u = u * (p.max_accel / norm)
        return tether.Command(control=(float(u[0]), float(u[1])), phi=squared)
