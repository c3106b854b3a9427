"""An RGB frame of a simulation state (the environment's ``render()``): the workspace, its
obstacles, the agents (informed ones orange, unicycles with their heading), the proximity
graph (grey) and a formation's desired edges (green within range, red beyond), the goal
of a rendezvous. Drawn with matplotlib's Agg canvas, no display and no pyplot state.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from tether_core.geometry import norms
from tether_world.simulation import Simulation

GREEN, RED = (0.1, 0.6, 0.1, 1.0), (0.85, 0.1, 0.1, 1.0)


class Renderer:
    """Frames of one scenario's states, ``size`` pixels square."""

    def __init__(self, sim: Simulation, size: int = 400) -> None:
        scenario = sim.scenario
        self.figure = Figure(figsize=(size / 100, size / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.0, 0.0, 1.0, 1.0))
        r = scenario.world.workspace_radius
        ax.set_xlim(-1.05 * r, 1.05 * r)
        ax.set_ylim(-1.05 * r, 1.05 * r)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.add_patch(Circle((0.0, 0.0), r, fill=False, color="black", lw=1.0))
        obstacles = sim.sensor.obstacles
        if len(obstacles):
            ax.scatter(obstacles[:, 0], obstacles[:, 1], s=30, c="black", marker="x")
        goal = getattr(scenario.task, "goal", None)
        if goal is not None:
            ax.scatter([goal[0]], [goal[1]], s=80, marker="*", c="gold", edgecolors="black",
                       zorder=4)
        self.graph = LineCollection([], colors="0.6", linewidths=0.6, zorder=1)
        self.desired = LineCollection([], linewidths=1.2, zorder=2)
        ax.add_collection(self.graph)
        ax.add_collection(self.desired)
        informed = set(getattr(scenario.task, "informed", ()))
        colours = ["tab:orange" if a in informed else "tab:blue" for a in sim.agent_ids]
        self.dots = ax.scatter(np.zeros(sim.n), np.zeros(sim.n), s=18, c=colours, zorder=3)
        # every plant with a heading (a unicycle, limited or not, an FMU mapping theta)
        self.heading = np.array([scenario.plant(i).heading for i in range(sim.n)], dtype=float)
        self.arrows = (ax.quiver(np.zeros(sim.n), np.zeros(sim.n), np.zeros(sim.n),
                                 np.zeros(sim.n), angles="xy", scale_units="xy",
                                 scale=1.0, width=0.004, color="tab:blue", zorder=3)
                       if self.heading.any() else None)
        self.arrow = 0.06 * r

    def frame(self, sim: Simulation) -> np.ndarray:
        pos = sim.pose[:, :2]
        self.dots.set_offsets(pos)
        pi, pj = sim.pairs
        upper = pi < pj
        self.graph.set_segments(list(np.stack([pos[pi[upper]], pos[pj[upper]]], axis=1)))
        task = sim.task_error
        if task.kind == "formation" and len(task.edges):
            a, b = pos[task.edges[:, 0]], pos[task.edges[:, 1]]
            up = norms(b - a) <= sim.sensor.sensing_radius
            self.desired.set_segments(list(np.stack([a, b], axis=1)))
            self.desired.set_color([GREEN if u else RED for u in up.tolist()])
        if self.arrows is not None:
            theta = sim.pose[:, 2]
            length = self.arrow * self.heading  # none for plants without a heading
            self.arrows.set_offsets(pos)
            self.arrows.set_UVC(length * np.cos(theta), length * np.sin(theta))
        self.canvas.draw()  # type: ignore[no-untyped-call]
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()  # type: ignore[no-untyped-call]
