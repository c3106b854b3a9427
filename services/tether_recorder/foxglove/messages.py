"""The SDK messages of a run: what the Rerun recording shows, as Foxglove's schemas.

Entity ids are the Rerun entity paths of docs/viewer.md and the colours tether_recorder.scene's;
the frame is ``world``, z up (Foxglove needs no y-flip). Every message's ``timestamp`` is
simulated time: tick k at t_k seconds after the epoch (the same as its log time). Numbers are
float64 end to end (the schemas' positions are doubles): an agent's x and y are the world's,
bit for bit, and its heading is the rotation about z with components sin(theta/2),
cos(theta/2).

What Foxglove's schemas cannot say is said in JSON: the per-tick metrics and phi_i
(:data:`METRICS_SCHEMA`, a JSON Schema of ours, which the Plot panel reads by field path).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    PosesInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from tether_core.geometry import norms
from tether_core.metrics import SERIES as METRIC_SERIES
from tether_core.sensing import close_pairs_with_distance
from tether_recorder.frames import EVENT_LEVELS, TRAIL_POINTS, TRAIL_SAMPLES, describe
from tether_recorder.scene import (
    BOUNDARY,
    BROKEN,
    ESCAPE,
    FORMATION,
    GOAL,
    LINK,
    MESSAGE,
    OBSTACLE,
    SENSING,
    Scene,
    circles,
)
from tether_schemas.wire import EventMsg, StateMsg

FRAME = "world"
MAP = "world/map"
LOG_LEVELS = {"DEBUG": LogLevel.Debug, "INFO": LogLevel.Info, "WARN": LogLevel.Warning,
              "WARNING": LogLevel.Warning, "ERROR": LogLevel.Error, "FATAL": LogLevel.Fatal}
# Heights, so that the flat things are drawn in Rerun's order (sensing under the graph
# under the agents).
Z_SENSING, Z_TRAILS, Z_GRAPH, Z_MESSAGES, Z_DESIRED, Z_MAP = 0.0, 0.005, 0.01, 0.012, 0.015, 0.0

_NULLABLE = {"type": ["number", "null"]}
METRICS_SCHEMA: dict[str, Any] = {
    "title": "tether.Metrics",
    "description": "The world's per-tick metrics of a Tether run (metrics.npz), and each "
                   "agent's phi_i as reported with the commands that reached this tick.",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "minimum": 0},
        "t": {"type": "number", "description": "simulated time, s"},
        **{key: {**_NULLABLE, "description": f"metrics.npz {key!r}"} for key in METRIC_SERIES},
        "phi": {"type": "object", "additionalProperties": _NULLABLE,
                "description": "phi_i by agent id; empty at tick 0, null for a missed command"},
    },
    "required": ["tick", "t", "phi", *METRIC_SERIES],
    "additionalProperties": _NULLABLE,
}

_ORIGIN = Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
               orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
_UPRIGHT = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def nanoseconds(seconds: float) -> int:
    """Simulated time as the SDK's log time (u64 ns)."""
    return round(seconds * 1e9)


def stamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def color(rgb: tuple[int, ...] | np.ndarray, alpha: int | None = None) -> Color:
    c = [int(v) for v in rgb]
    a = alpha if alpha is not None else (c[3] if len(c) > 3 else 255)
    return Color(r=c[0] / 255, g=c[1] / 255, b=c[2] / 255, a=a / 255)


def heading(theta: float) -> Quaternion:
    """A rotation by theta about z."""
    if theta == 0.0:
        return _UPRIGHT
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def pose(x: float, y: float, z: float = 0.0, theta: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=heading(theta))


def _line(kind: LinePrimitiveLineType, xy: np.ndarray, fill: Color, thickness: float,
          z: float) -> LinePrimitive:
    points = [Point3(x=x, y=y, z=z)
              for x, y in np.asarray(xy, dtype=np.float64).reshape(-1, 2).tolist()]
    return LinePrimitive(type=kind, pose=_ORIGIN, thickness=thickness, points=points, color=fill)


def _indexed(points: list[Point3], edges: np.ndarray, fill: Color, thickness: float,
             z: float) -> LinePrimitive:
    """A line list of ``edges`` (E, 2) between ``points``, by index, ``z`` above them."""
    return LinePrimitive(type=LinePrimitiveLineType.LineList, pose=pose(0.0, 0.0, z),
                         thickness=thickness, points=points if len(edges) else [], color=fill,
                         indices=np.asarray(edges, dtype=np.int64).reshape(-1).tolist())


def _sphere(x: float, y: float, diameter: float, fill: Color, z: float = 0.0) -> SpherePrimitive:
    return SpherePrimitive(pose=pose(x, y, z), size=Vector3(x=diameter, y=diameter, z=diameter),
                           color=fill)


def _arrow(x: float, y: float, theta: float, length: float, diameter: float,
           fill: Color) -> ArrowPrimitive:
    return ArrowPrimitive(pose=pose(x, y, 0.0, theta), shaft_length=0.75 * length,
                          shaft_diameter=diameter, head_length=0.25 * length,
                          head_diameter=3 * diameter, color=fill)


def _entity(eid: str, when: Timestamp, **primitives: Any) -> SceneEntity:
    return SceneEntity(timestamp=when, frame_id=FRAME, id=eid, **primitives)


class Trails:
    """Sampled past positions, every few ticks, as tether_recorder.frames draws them."""

    def __init__(self, scene: Scene) -> None:
        n = scene.n
        self.every = max(1, math.ceil(scene.ticks / TRAIL_SAMPLES))
        self.length = max(2, min(TRAIL_SAMPLES + 1, TRAIL_POINTS // max(n, 1)))
        self.last_tick = scene.ticks
        self.points = np.zeros((0, n, 2))

    def sampled(self, tick: int) -> bool:
        return tick % self.every == 0 or tick >= self.last_tick or not len(self.points)

    def add(self, tick: int, pos: np.ndarray) -> bool:
        """Take the positions of ``tick`` if it is a sample; whether it was."""
        if not self.sampled(tick):
            return False
        self.points = np.concatenate([self.points[-(self.length - 1):], pos[None]])
        return True

    def rewind(self, upto: int, pose_at: Any) -> None:
        """The trails as they were after ticks 0 .. upto - 1 (a seek), from ``pose_at(k)``,
        the (N, 3) poses of tick k."""
        samples = list(range(0, upto, self.every))[-self.length:]
        n = self.points.shape[1]
        self.points = np.stack([np.asarray(pose_at(k))[:, :2] for k in samples]) if samples \
            else np.zeros((0, n, 2))


class SceneMessages:
    """The messages of one run: the static scene once, the rest per state."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.colors = scene.agent_colors()
        self.fills = [color(c) for c in self.colors]
        self.trail_fills = [color(c, 150) for c in self.colors]
        self.formation_codes = scene.edges[:, 0] * scene.n + scene.edges[:, 1]

    def static(self, ns: int) -> SceneUpdate:
        """Workspace boundary, obstacles and their buffer, the rendezvous goal."""
        s, when = self.scene, stamp(ns)
        ring = circles(np.zeros((1, 2)), s.workspace_radius, 256)[0]
        entities = [_entity(f"{MAP}/boundary", when, lines=[
            _line(LinePrimitiveLineType.LineStrip, ring, color(BOUNDARY), 0.06, Z_MAP)])]
        if len(s.obstacles):
            entities.append(_entity(f"{MAP}/obstacles", when, spheres=[
                _sphere(x, y, 0.24, color(OBSTACLE)) for x, y in s.obstacles.tolist()]))
            entities.append(_entity(f"{MAP}/obstacles/buffer", when, lines=[
                _line(LinePrimitiveLineType.LineStrip, ring, color(OBSTACLE, 110), 0.02, Z_MAP)
                for ring in circles(s.obstacles, s.collision_buffer)]))
        if s.goal is not None:
            gx, gy = (float(v) for v in s.goal)
            entities.append(_entity(f"{MAP}/goal", when, spheres=[
                _sphere(gx, gy, 0.2, color(GOAL))], texts=[TextPrimitive(
                    pose=pose(gx, gy, 0.2), billboard=True, font_size=14.0,
                    scale_invariant=True, color=color(GOAL), text="p*")]))
            entities.append(_entity(f"{MAP}/goal/heading", when, arrows=[
                _arrow(gx, gy, s.goal_heading, 0.6, 0.03, color(GOAL))]))
        return SceneUpdate(entities=entities)

    def poses(self, ns: int, xyt: np.ndarray) -> PosesInFrame:
        """x, y and the heading of every agent, in the scenario's agent order."""
        return PosesInFrame(timestamp=stamp(ns), frame_id=FRAME,
                            poses=[pose(x, y, 0.0, th) for x, y, th in xyt.tolist()])

    def map(self, ns: int, xyt: np.ndarray, links: np.ndarray | None = None) -> SceneUpdate:
        """Agents, headings, sensing disks, the graph, the links the neighbour messages
        crossed to reach this state's readings (when ``links`` is given: (E, 2) agent
        indices, sender first; empty clears the last ones) and the desired shape.

        Cheap for crowds: the agents' poses are built once and shared by their spheres and
        disks, and every line between agents indexes one list of the agents' points (its
        height in the line's pose) instead of repeating two points per edge."""
        s, when = self.scene, stamp(ns)
        pos = xyt[:, :2]
        xy = pos.tolist()
        at = [Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_UPRIGHT) for x, y in xy]
        points = [Point3(x=x, y=y, z=0.0) for x, y in xy]
        ball = Vector3(x=s.collision_buffer, y=s.collision_buffer, z=s.collision_buffer)
        entities = [_entity(f"{MAP}/agents", when, spheres=[  # the Rerun view's radius 0.5 delta_1
            SpherePrimitive(pose=p, size=ball, color=fill)
            for p, fill in zip(at, self.fills, strict=True)])]
        if s.unicycle.any():
            length = 0.35 * s.sensing_radius
            fills = [f for f, u in zip(self.fills, s.unicycle.tolist(), strict=True) if u]
            entities.append(_entity(f"{MAP}/agents/heading", when, arrows=[
                _arrow(x, y, th, length, 0.05, fill)
                for (x, y, th), fill in zip(xyt[s.unicycle].tolist(), fills, strict=True)]))
        r, sensing = s.sensing_radius, color(SENSING)
        disk = Vector3(x=2 * r, y=2 * r, z=0.002)
        entities.append(_entity(f"{MAP}/sensing", when, cylinders=[  # at Z_SENSING, 0
            CylinderPrimitive(pose=p, size=disk, bottom_scale=1.0, top_scale=1.0, color=sensing)
            for p in at]))
        entities.extend(self._graph(when, pos, points))
        if links is not None:
            entities.append(_entity(f"{MAP}/messages", when, lines=[_indexed(
                points, links, color(MESSAGE, 160), 0.04, Z_MESSAGES)]))
        if s.shape is not None:
            ghost = (s.shape - s.shape.mean(axis=0) + pos.mean(axis=0)).tolist()
            faint = color(FORMATION, 110)
            small = Vector3(x=0.6 * s.collision_buffer, y=0.6 * s.collision_buffer,
                            z=0.6 * s.collision_buffer)
            entities.append(_entity(f"{MAP}/desired", when, spheres=[
                SpherePrimitive(pose=pose(x, y, Z_DESIRED), size=small, color=faint)
                for x, y in ghost]))
            entities.append(_entity(f"{MAP}/desired/edges", when, lines=[_indexed(
                [Point3(x=x, y=y, z=0.0) for x, y in ghost], s.edges, faint, 0.02, Z_DESIRED)]))
        return SceneUpdate(entities=entities)

    def _graph(self, when: Timestamp, pos: np.ndarray, points: list[Point3],
               ) -> list[SceneEntity]:
        """As FrameLogger._graph: plain links, the escape region, formation edges, broken."""
        s, n = self.scene, self.scene.n
        i, j, d = close_pairs_with_distance(pos, s.sensing_radius)
        escape = d > s.sensing_radius - s.connectivity_buffer
        formation = np.isin(i * n + j, self.formation_codes)
        pairs = np.stack([i, j], axis=1)
        graph = [("links", LINK, 0.024, pairs[~formation & ~escape]),
                 ("escape", ESCAPE, 0.03, pairs[escape])]
        if len(s.edges):
            a, b = s.edges[:, 0], s.edges[:, 1]
            graph += [("formation", FORMATION, 0.06, pairs[formation & ~escape]),
                      ("broken", BROKEN, 0.06,
                       s.edges[norms(pos[b] - pos[a]) > s.sensing_radius])]
        return [_entity(f"{MAP}/graph/{name}", when, lines=[
            _indexed(points, edges, color(rgb), thickness, Z_GRAPH)])
            for name, rgb, thickness, edges in graph]

    def trails(self, ns: int, trails: Trails) -> SceneUpdate:
        points = trails.points
        lines = [] if len(points) < 2 else [
            _line(LinePrimitiveLineType.LineStrip, points[:, k], fill, 0.024, Z_TRAILS)
            for k, fill in enumerate(self.trail_fills)]
        return SceneUpdate(entities=[_entity(f"{MAP}/trails", stamp(ns), lines=lines)])


def metrics(state: StateMsg) -> dict[str, Any]:
    """The tether.Metrics message of a state: tick, t, every series, phi by agent id (none
    at tick 0); null where the world has none or NaN."""
    out: dict[str, Any] = {"tick": state.tick, "t": state.t}
    for key in METRIC_SERIES:
        out[key] = _finite(state.metrics.get(key))
    for key, value in state.metrics.items():  # series this Tether does not know yet
        if key not in out:
            out[key] = _finite(value)
    out["phi"] = {a: _finite(v) for a, v in zip(state.agent_ids, state.phi, strict=True)} \
        if state.phi else {}
    return out


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def log(event: EventMsg, dt: float) -> tuple[int, Log]:
    """An event as a foxglove.Log, worded as in the Rerun text log; and its log time."""
    ns = nanoseconds(event.t if event.t is not None else event.tick * dt)
    level = LOG_LEVELS.get(EVENT_LEVELS.get(event.kind, "INFO"), LogLevel.Info)
    return ns, Log(timestamp=stamp(ns), level=level, message=describe(event), name="tether")
