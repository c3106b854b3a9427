"""MCAP for Foxglove (and the ROS 2 world's tools): the run as the Rerun recording shows it.

Written with the ``mcap`` library, JSON-encoded (message encoding ``json``) against
Foxglove's published JSON Schemas (schema encoding ``jsonschema``;
tether_export.foxglove_schemas), so Foxglove's 3D, Plot and Log panels read it as is.
Log and publish times, and every message's ``timestamp``, are simulated time: tick k at
t_k seconds after the epoch, so the file starts at 1970-01-01 00:00:00 and lasts the run's
simulated duration.

Topics (entity ids mirror the Rerun entity paths of docs/viewer.md, colours are
tether_recorder.scene's, frame ``world``, z up):

- ``/world/map/static`` (foxglove.SceneUpdate, once, at t = 0): workspace boundary,
  obstacles and their buffer, the rendezvous goal and its heading;
- ``/world/map`` (foxglove.SceneUpdate, every tick): agents (spheres of diameter delta_1,
  informed robots orange), unicycles' headings (arrows), sensing disks of radius R
  (translucent cylinders), the graph (``graph/links``, ``graph/escape`` orange,
  ``graph/formation`` green, ``graph/broken`` red: line lists), the desired shape at
  the centroid;
- ``/world/map/trails`` (foxglove.SceneUpdate, every few ticks, as in the recorder);
- ``/world/agents/poses`` (foxglove.PosesInFrame, every tick): x, y and the heading as
  a rotation about z, in the order of the channel's ``agent_ids`` metadata;
- ``/metrics`` (tether.Metrics, every tick): tick, t, every series of metrics.npz and
  ``phi`` by agent id (phi_i reported with the commands that reached tick k, as in the
  Rerun view: empty at tick 0); null where the run has NaN;
- ``/events`` (foxglove.Log): each line of events.jsonl, as the Rerun text log shows it.

The resolved scenario is attached (``scenario.json``) and the run id, scenario name and
agent ids are in the ``tether`` metadata record.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tether_core.geometry import norms
from tether_core.metrics import SERIES as METRIC_SERIES
from tether_core.sensing import close_pairs_with_distance
from tether_export.foxglove_schemas import FOXGLOVE_SCHEMAS
from tether_export.rundata import RunData
from tether_recorder.frames import EVENT_LEVELS, TRAIL_POINTS, TRAIL_SAMPLES, describe
from tether_recorder.scene import (
    BOUNDARY,
    BROKEN,
    ESCAPE,
    FORMATION,
    GOAL,
    LINK,
    OBSTACLE,
    SENSING,
    Scene,
    circles,
)
from tether_schemas.wire import EventMsg

FRAME = "world"
MAP = "world/map"
TOPIC_STATIC = "/world/map/static"
TOPIC_SCENE = "/world/map"
TOPIC_TRAILS = "/world/map/trails"
TOPIC_POSES = "/world/agents/poses"
TOPIC_METRICS = "/metrics"
TOPIC_EVENTS = "/events"
LIBRARY = "tether export (mcap-python)"

# foxglove.Log levels
LOG_LEVELS = {"DEBUG": 1, "INFO": 2, "WARN": 3, "WARNING": 3, "ERROR": 4, "FATAL": 5}
# foxglove.LineType
LINE_STRIP, LINE_LIST = 0, 2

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

_ORIGIN = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
           "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
_FOREVER = {"sec": 0, "nsec": 0}
# Heights, so that the flat things are drawn in Rerun's order (sensing under the graph
# under the agents).
Z_SENSING, Z_TRAILS, Z_GRAPH, Z_DESIRED, Z_MAP = 0.0, 0.005, 0.01, 0.015, 0.0


def _ns(seconds: float) -> int:
    return round(seconds * 1e9)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _finite(value: float) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def _color(rgb: tuple[int, ...] | np.ndarray, alpha: int | None = None) -> dict[str, float]:
    c = [int(v) for v in rgb]
    a = alpha if alpha is not None else (c[3] if len(c) > 3 else 255)
    return {"r": c[0] / 255, "g": c[1] / 255, "b": c[2] / 255, "a": a / 255}


def _pose(x: float, y: float, z: float = 0.0, theta: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2),
                            "w": math.cos(theta / 2)}}


def _points(xy: np.ndarray, z: float) -> list[dict[str, float]]:
    return [{"x": x, "y": y, "z": z} for x, y in np.asarray(xy, dtype=np.float64).tolist()]


def _line(kind: int, xy: np.ndarray, color: dict[str, float], thickness: float,
          z: float) -> dict[str, Any]:
    return {"type": kind, "pose": _ORIGIN, "thickness": thickness, "scale_invariant": False,
            "points": _points(xy.reshape(-1, 2), z), "color": color, "colors": [],
            "indices": []}


def _sphere(x: float, y: float, diameter: float, color: dict[str, float],
            z: float = 0.0) -> dict[str, Any]:
    return {"pose": _pose(x, y, z), "size": {"x": diameter, "y": diameter, "z": diameter},
            "color": color}


def _arrow(x: float, y: float, theta: float, length: float, diameter: float,
           color: dict[str, float]) -> dict[str, Any]:
    return {"pose": _pose(x, y, 0.0, theta), "shaft_length": 0.75 * length,
            "shaft_diameter": diameter, "head_length": 0.25 * length,
            "head_diameter": 3 * diameter, "color": color}


def _entity(eid: str, ns: int, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    entity: dict[str, Any] = {"timestamp": _stamp(ns), "frame_id": FRAME, "id": eid,
                              "lifetime": _FOREVER, "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


class McapScene:
    """The SceneUpdate entities of a run: static ones once, the rest per tick; the same
    geometry as tether_recorder.frames.FrameLogger draws."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        n = scene.n
        self.colors = scene.agent_colors()
        self.trail_every = max(1, math.ceil(scene.ticks / TRAIL_SAMPLES))
        self.trail_len = max(2, min(TRAIL_SAMPLES + 1, TRAIL_POINTS // max(n, 1)))
        self.trail = np.zeros((0, n, 2))
        self.formation_codes = scene.edges[:, 0] * n + scene.edges[:, 1]

    def static(self, ns: int) -> dict[str, Any]:
        s = self.scene
        entities = [_entity(f"{MAP}/boundary", ns, lines=[_line(
            LINE_STRIP, circles(np.zeros((1, 2)), s.workspace_radius, 256)[0].astype(np.float64),
            _color(BOUNDARY), 0.06, Z_MAP)])]
        if len(s.obstacles):
            entities.append(_entity(f"{MAP}/obstacles", ns, spheres=[
                _sphere(x, y, 0.24, _color(OBSTACLE)) for x, y in s.obstacles.tolist()]))
            entities.append(_entity(f"{MAP}/obstacles/buffer", ns, lines=[
                _line(LINE_STRIP, ring.astype(np.float64), _color(OBSTACLE, 110), 0.02, Z_MAP)
                for ring in circles(s.obstacles, s.collision_buffer)]))
        if s.goal is not None:
            gx, gy = (float(v) for v in s.goal)
            entities.append(_entity(f"{MAP}/goal", ns, spheres=[
                _sphere(gx, gy, 0.2, _color(GOAL))], texts=[{
                    "pose": _pose(gx, gy, 0.2), "billboard": True, "font_size": 14.0,
                    "scale_invariant": True, "color": _color(GOAL), "text": "p*"}]))
            entities.append(_entity(f"{MAP}/goal/heading", ns, arrows=[
                _arrow(gx, gy, s.goal_heading, 0.6, 0.03, _color(GOAL))]))
        return {"deletions": [], "entities": entities}

    def tick(self, ns: int, pose: np.ndarray) -> dict[str, Any]:
        s = self.scene
        pos = pose[:, :2]
        diameter = s.collision_buffer  # the Rerun view's radius 0.5 delta_1
        entities = [_entity(f"{MAP}/agents", ns, spheres=[
            _sphere(x, y, diameter, _color(c), 0.0)
            for (x, y), c in zip(pos.tolist(), self.colors, strict=True)])]
        if s.unicycle.any():
            length = 0.35 * s.sensing_radius
            entities.append(_entity(f"{MAP}/agents/heading", ns, arrows=[
                _arrow(x, y, th, length, 0.05, _color(c))
                for (x, y, th), c in zip(pose[s.unicycle].tolist(), self.colors[s.unicycle],
                                         strict=True)]))
        r = s.sensing_radius
        entities.append(_entity(f"{MAP}/sensing", ns, cylinders=[
            {"pose": _pose(x, y, Z_SENSING), "size": {"x": 2 * r, "y": 2 * r, "z": 0.002},
             "bottom_scale": 1.0, "top_scale": 1.0, "color": _color(SENSING)}
            for x, y in pos.tolist()]))
        entities.extend(self._graph(ns, pos))
        if s.shape is not None:
            ghost = s.shape - s.shape.mean(axis=0) + pos.mean(axis=0)
            a, b = s.edges[:, 0], s.edges[:, 1]
            entities.append(_entity(f"{MAP}/desired", ns, spheres=[
                _sphere(x, y, 0.6 * s.collision_buffer, _color(FORMATION, 110), Z_DESIRED)
                for x, y in ghost.tolist()]))
            entities.append(_entity(f"{MAP}/desired/edges", ns, lines=[_line(
                LINE_LIST, np.stack([ghost[a], ghost[b]], axis=1), _color(FORMATION, 110),
                0.02, Z_DESIRED)]))
        return {"deletions": [], "entities": entities}

    def _graph(self, ns: int, pos: np.ndarray) -> list[dict[str, Any]]:
        """As FrameLogger._graph: plain links, the escape region, formation edges, broken."""
        s, n = self.scene, self.scene.n
        i, j, d = close_pairs_with_distance(pos, s.sensing_radius)
        escape = d > s.sensing_radius - s.connectivity_buffer
        formation = np.isin(i * n + j, self.formation_codes)

        def segments(a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> np.ndarray:
            return np.stack([pos[a[keep]], pos[b[keep]]], axis=1)

        graph = [("links", LINK, 0.024, segments(i, j, ~formation & ~escape)),
                 ("escape", ESCAPE, 0.03, segments(i, j, escape))]
        if len(s.edges):
            a, b = s.edges[:, 0], s.edges[:, 1]
            graph += [("formation", FORMATION, 0.06, segments(i, j, formation & ~escape)),
                      ("broken", BROKEN, 0.06,
                       segments(a, b, norms(pos[b] - pos[a]) > s.sensing_radius))]
        return [_entity(f"{MAP}/graph/{name}", ns, lines=[
            _line(LINE_LIST, seg, _color(color), thickness, Z_GRAPH)])
            for name, color, thickness, seg in graph]

    def trails(self, ns: int, tick: int, last: bool, pos: np.ndarray) -> dict[str, Any] | None:
        """Sampled past positions, every few ticks (None between samples)."""
        if not (tick % self.trail_every == 0 or last or not len(self.trail)):
            return None
        self.trail = np.concatenate([self.trail[-(self.trail_len - 1):], pos[None]])
        lines = [] if len(self.trail) < 2 else [
            _line(LINE_STRIP, self.trail[:, k], _color(c, 150), 0.024, Z_TRAILS)
            for k, c in enumerate(self.colors)]
        return {"deletions": [], "entities": [_entity(f"{MAP}/trails", ns, lines=lines)]}


def metrics_message(run: RunData, k: int) -> dict[str, Any]:
    msg: dict[str, Any] = {"tick": k, "t": float(run.t[k])}
    for key in METRIC_SERIES:
        values = run.series.get(key)
        msg[key] = _finite(values[k]) if values is not None and k < len(values) else None
    for key, values in run.series.items():  # series this Tether does not know yet
        if key not in msg:
            msg[key] = _finite(values[k]) if k < len(values) else None
    msg["phi"] = {} if k == 0 else {
        a: _finite(v) for a, v in zip(run.agent_ids, run.phi[k - 1].tolist(), strict=True)}
    return msg


def poses_message(ns: int, pose: np.ndarray) -> dict[str, Any]:
    return {"timestamp": _stamp(ns), "frame_id": FRAME,
            "poses": [_pose(x, y, 0.0, th) for x, y, th in pose.tolist()]}


def log_message(event: EventMsg, dt: float) -> tuple[int, dict[str, Any]]:
    ns = _ns(event.t if event.t is not None else event.tick * dt)
    level = LOG_LEVELS.get(EVENT_LEVELS.get(event.kind, "INFO"), 2)
    return ns, {"timestamp": _stamp(ns), "level": level, "message": describe(event),
                "name": "tether", "file": "", "line": 0}


def messages(run: RunData) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time in ns, message) of the whole run, in time order."""
    scene = McapScene(run.scene)
    events = sorted(run.events, key=lambda e: e.tick)
    e = 0
    last = run.ticks - 1
    for k in range(run.ticks):
        ns = _ns(float(run.t[k]))
        pose = np.asarray(run.pose[k], dtype=np.float64)
        if k == 0:
            yield TOPIC_STATIC, ns, scene.static(ns)
        yield TOPIC_SCENE, ns, scene.tick(ns, pose)
        trails = scene.trails(ns, k, k == last, pose[:, :2])
        if trails is not None:
            yield TOPIC_TRAILS, ns, trails
        yield TOPIC_POSES, ns, poses_message(ns, pose)
        yield TOPIC_METRICS, ns, metrics_message(run, k)
        while e < len(events) and (events[e].tick <= k or k == last):
            yield (TOPIC_EVENTS, *log_message(events[e], run.scene.dt))
            e += 1


CHANNELS = (  # topic, schema name
    (TOPIC_STATIC, "foxglove.SceneUpdate"),
    (TOPIC_SCENE, "foxglove.SceneUpdate"),
    (TOPIC_TRAILS, "foxglove.SceneUpdate"),
    (TOPIC_POSES, "foxglove.PosesInFrame"),
    (TOPIC_METRICS, "tether.Metrics"),
    (TOPIC_EVENTS, "foxglove.Log"),
)


def schema_texts() -> dict[str, bytes]:
    """Every schema the export uses, by name, as written into the file."""
    return {**{name: text.encode() for name, text in FOXGLOVE_SCHEMAS.items()},
            "tether.Metrics": json.dumps(METRICS_SCHEMA, indent=2).encode()}


def write_mcap(run: RunData, out: Path) -> tuple[Path, int]:
    """Write ``out`` (atomically: a temporary name, then renamed); returns it and the
    number of messages."""
    from mcap.writer import CompressionType, Writer

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    count = 0
    try:
        with tmp.open("wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            writer.start(profile="", library=LIBRARY)
            schemas = {name: writer.register_schema(name=name, encoding="jsonschema", data=data)
                       for name, data in schema_texts().items()}
            ids = ",".join(run.agent_ids)
            channels = {topic: writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schemas[name],
                metadata={"agent_ids": ids} if topic == TOPIC_POSES else {})
                for topic, name in CHANNELS}
            writer.add_metadata("tether", {"run_id": run.run_id, "scenario": run.scene.name,
                                           "agent_ids": json.dumps(list(run.agent_ids))})
            writer.add_attachment(create_time=0, log_time=0, name="scenario.json",
                                  media_type="application/json",
                                  data=run.scenario_json.encode())
            for topic, ns, msg in messages(run):
                data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
                writer.add_message(channel_id=channels[topic], log_time=ns, publish_time=ns,
                                   data=data, sequence=count)
                count += 1
            writer.finish()
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out, count

