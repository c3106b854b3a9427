"""The static scene of a run, from its scenario file, logged once with ``static=True``.

Everything here is what the scenario fixes (workspace, obstacles, desired
shape and edges, goal, radii); nothing is measured. The figures reuse
:class:`Scene` so that plots and viewer draw the same geometry.

Rerun's 2D views put y downwards (rerun issue #1387), so the map is logged
under ``world/map``, which carries a static y-flip transform: coordinates stay
the world's, and the "UF" reads the right way up.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

MAP = "world/map"

# Colours (RGB): the viewer and the figures use the same ones.
AGENT = (31, 119, 180)
INFORMED = (255, 127, 14)
OBSTACLE = (140, 20, 20)
BOUNDARY = (120, 120, 120)
LINK = (150, 150, 150)
FORMATION = (44, 160, 44)
ESCAPE = (255, 160, 0)
BROKEN = (214, 39, 40)
SENSING = (31, 119, 180, 70)
GOAL = (148, 103, 189)

CIRCLE_SEGMENTS = 48


@dataclass(frozen=True)
class Scene:
    """What the scenario says about the picture, with agent ids turned into indices."""

    name: str
    agent_ids: tuple[str, ...]
    kind: str  # "formation" or "rendezvous"
    dt: float
    ticks: int
    workspace_radius: float
    sensing_radius: float
    collision_buffer: float  # delta_1
    connectivity_buffer: float  # delta_2
    obstacles: np.ndarray  # (M, 2)
    edges: np.ndarray  # (E, 2) formation edges, i < j; empty for rendezvous
    shape: np.ndarray | None  # (N, 2) desired positions (formation)
    goal: np.ndarray | None  # (2,) p* (rendezvous)
    goal_heading: float
    informed: np.ndarray  # (N,) bool
    unicycle: np.ndarray  # (N,) bool
    starts: np.ndarray  # (N, 2) start positions
    # agents whose plant has a velocity (own state vx and vy: a double integrator's)
    velocity: np.ndarray | None = None  # (N,) bool

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Scene:
        ids = scenario.agent_ids
        index = {a: k for k, a in enumerate(ids)}
        task = scenario.task
        edges = np.zeros((0, 2), dtype=np.intp)
        shape = goal = None
        informed = np.zeros(len(ids), dtype=bool)
        heading = 0.0
        if task.kind == "formation":
            if task.edges:
                edges = np.sort(np.array([[index[a], index[b]] for a, b in task.edges],
                                         dtype=np.intp), axis=1)
            shape = np.array([task.shape[a] for a in ids], dtype=np.float64)
        elif task.kind == "rendezvous":
            goal = np.array(task.goal, dtype=np.float64)
            heading = float(task.goal_heading)
        if task.kind != "formation":
            informed = np.array([a in task.informed for a in ids], dtype=bool)
        return cls(
            name=scenario.name,
            agent_ids=ids,
            kind=task.kind,
            dt=scenario.time.dt,
            ticks=scenario.time.ticks,
            workspace_radius=scenario.world.workspace_radius,
            sensing_radius=scenario.world.sensing_radius,
            collision_buffer=task.collision_buffer,
            connectivity_buffer=task.connectivity_buffer,
            obstacles=np.array(scenario.world.obstacles, dtype=np.float64).reshape(-1, 2),
            edges=edges,
            shape=shape,
            goal=goal,
            goal_heading=heading,
            informed=informed,
            # every plant with a heading (a unicycle, limited or not, an FMU mapping theta)
            unicycle=np.array([scenario.plant(i).heading for i in range(len(scenario.agents))],
                              dtype=bool),
            starts=scenario.starts_array()[:, :2],
            velocity=np.array([{"vx", "vy"} <= set(scenario.plant(i).own)
                               for i in range(len(scenario.agents))], dtype=bool),
        )

    @property
    def n(self) -> int:
        return len(self.agent_ids)

    def view_bounds(self) -> tuple[float, float, float, float]:
        """A square around the starts, obstacles and goal, R_s more on each side (the shape
        if larger), within the workspace: where the action is, for the first view."""
        r = self.workspace_radius
        points = [self.starts, self.obstacles] + ([self.goal[None]] if self.goal is not None
                                                  else [])
        xy = np.concatenate([p for p in points if len(p)])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        room = self.sensing_radius
        if self.shape is not None:
            room = max(room, float(np.ptp(self.shape, axis=0).max()) / 2)
        half = min(float((hi - lo).max()) / 2 + room, 1.05 * r)
        cx, cy = np.clip((lo + hi) / 2, -1.05 * r + half, 1.05 * r - half)
        return float(cx - half), float(cx + half), float(cy - half), float(cy + half)

    def agent_colors(self) -> np.ndarray:
        """(N, 3) uint8: informed robots stand out."""
        colors = np.tile(np.array(AGENT, dtype=np.uint8), (self.n, 1))
        colors[self.informed] = INFORMED
        return colors


@functools.cache  # the same few polylines every tick
def unit_circle(segments: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """(segments + 1, 2): a closed polyline of the unit circle."""
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def circles(centres: np.ndarray, radius: float, segments: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """(K, segments + 1, 2) float32: one closed polyline per centre."""
    ring = (radius * unit_circle(segments)).astype(np.float32)
    out: np.ndarray = np.asarray(centres, dtype=np.float32)[:, None, :] + ring[None, :, :]
    return out


def log_scene(rec: Any, scene: Scene) -> None:
    """The static entities: boundary, obstacles, goal, and the series' names and colours."""
    import rerun as rr

    rec.log(MAP, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    rec.log(f"{MAP}/boundary", rr.LineStrips2D(circles(np.zeros((1, 2)), scene.workspace_radius,
                                                       256), radii=0.03, colors=BOUNDARY,
                                               labels="workspace boundary", show_labels=False),
            static=True)
    if len(scene.obstacles):
        rec.log(f"{MAP}/obstacles", rr.Points2D(scene.obstacles, radii=0.12, colors=OBSTACLE),
                static=True)
        rec.log(f"{MAP}/obstacles/buffer",
                rr.LineStrips2D(circles(scene.obstacles, scene.collision_buffer), radii=0.01,
                                colors=(*OBSTACLE, 110)), static=True)
    if scene.goal is not None:
        rec.log(f"{MAP}/goal", rr.Points2D([scene.goal], radii=0.1, colors=GOAL, labels="p*"),
                static=True)
        rec.log(f"{MAP}/goal/heading", rr.Arrows2D(
            origins=[scene.goal], vectors=[[0.6 * np.cos(scene.goal_heading),
                                            0.6 * np.sin(scene.goal_heading)]],
            radii=0.03, colors=GOAL), static=True)
    for path, name, color in SERIES:
        rec.log(path, rr.SeriesLines(names=name, colors=color, widths=2.0), static=True)
    rec.log("metrics/phi", rr.SeriesLines(names=list(scene.agent_ids),
                                          colors=_palette(scene.n), widths=1.0), static=True)


# Time series of StateMsg.metrics: entity path, legend name, colour.
SERIES: tuple[tuple[str, str, tuple[int, int, int]], ...] = (
    ("metrics/fiedler", "Fiedler value λ2", (31, 119, 180)),
    ("metrics/connected", "connected (1 = yes)", (44, 160, 44)),
    ("metrics/error", "error", (214, 39, 40)),
    ("metrics/heading_error", "max heading error (rad)", (148, 103, 189)),
    ("metrics/distance/min_pair", "min pair distance", (31, 119, 180)),
    ("metrics/distance/min_obstacle", "min obstacle distance", (140, 20, 20)),
    ("metrics/distance/min_boundary", "min boundary distance", (120, 120, 120)),
    ("metrics/edges_broken", "edges broken", (214, 39, 40)),
    ("metrics/messages/sent", "messages sent", (31, 119, 180)),
    ("metrics/messages/delivered", "messages delivered", (44, 160, 44)),
    ("metrics/messages/dropped", "messages dropped", (214, 39, 40)),
)
# StateMsg.metrics key of each series, in SERIES order.
METRIC_KEYS = ("fiedler", "connected", "error", "heading_error", "min_pair_distance",
               "min_obstacle_distance", "min_boundary_distance", "edges_broken",
               "messages_sent", "messages_delivered", "messages_dropped")
# The links a neighbour message crossed, drawn with the state whose readings it reached.
MESSAGE = (255, 170, 0)


def _palette(n: int) -> np.ndarray:
    """n distinct-enough colours (matplotlib's tab20, repeated)."""
    tab20 = np.array([
        (31, 119, 180), (174, 199, 232), (255, 127, 14), (255, 187, 120), (44, 160, 44),
        (152, 223, 138), (214, 39, 40), (255, 152, 150), (148, 103, 189), (197, 176, 213),
        (140, 86, 75), (196, 156, 148), (227, 119, 194), (247, 182, 210), (127, 127, 127),
        (199, 199, 199), (188, 189, 34), (219, 219, 141), (23, 190, 207), (158, 218, 229),
    ], dtype=np.uint8)
    return tab20[np.arange(n) % len(tab20)]
# A plant's velocity (a double integrator's vx, vy), drawn from each agent: 1 s of travel.
VELOCITY = (23, 190, 207)
