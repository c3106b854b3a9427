"""Per-tick logging of StateMsgs: one Rerun call per entity kind, never one per agent.

A tick is logged on two timelines, ``tick`` (sequence) and ``sim_time``
(duration, s). The numbers shown come from the world: the series are
StateMsg.metrics and StateMsg.phi as published. Only display geometry is
derived here from the published poses: which pairs are within the sensing
radius (:func:`tether_core.sensing.close_pairs`, the world's own criterion),
which of those are in the escape region (R - delta_2 < d <= R), trails, and the
desired shape drawn at the group's centroid (the task fixes the shape up to a
translation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tether_core.geometry import norms
from tether_core.sensing import close_pairs_with_distance
from tether_recorder.scene import (
    BROKEN,
    ESCAPE,
    FORMATION,
    LINK,
    MAP,
    MESSAGE,
    METRIC_KEYS,
    SENSING,
    SERIES,
    VELOCITY,
    Scene,
    circles,
)
from tether_schemas.wire import EventMsg, StateMsg

# Trails: a position every few ticks, at most TRAIL_SAMPLES per agent and TRAIL_POINTS in
# all (more agents, shorter trails); re-logged only when a sample is added.
TRAIL_SAMPLES = 100
TRAIL_POINTS = 20_000
# From this many states at once, send_columns (one call per entity kind) beats log per tick.
BATCH_MIN = 4
# Above this many agents, labels would hide the picture.
LABEL_MAX = 60
EVENT_LEVELS = {"run_start": "INFO", "run_stop": "INFO", "edge_restore": "INFO",
                "edge_break": "WARN", "deadline_missed": "WARN", "command_dropped": "WARN"}


def strips_arrow(*arrays: np.ndarray) -> Any:
    """Polylines, given as (E, K, 2) arrays (K may differ between arrays), as Rerun's
    LineStrip2D arrow array, built in one piece.

    rerun 0.41 converts an ndarray of strips with a Python loop per strip (about
    1 ms for 6000 edges); built here with numpy offsets it takes ~30 us. Rerun
    takes an arrow array of the component's own type as is.
    """
    import pyarrow as pa  # type: ignore[import-untyped]
    from rerun.components import LineStrip2DBatch
    from rerun.encodings import Vec2DBatch

    lengths = np.concatenate([np.full(a.shape[0], a.shape[1], dtype=np.int32) for a in arrays])
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths, dtype=np.int32)]).astype(np.int32))
    points = np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1, 2) for a in arrays])
    inner = Vec2DBatch(np.ascontiguousarray(points)).as_arrow_array()
    return pa.ListArray.from_arrays(offsets, inner, type=LineStrip2DBatch._ARROW_DATATYPE)


@dataclass
class Frame:
    """One state as entities: map geometry by entity name (under world/map), series."""

    tick: int
    t: float
    points: dict[str, np.ndarray] = field(default_factory=dict)  # (K, 2)
    strips: dict[str, np.ndarray] = field(default_factory=dict)  # (E, K, 2)
    # arrows by entity name (agents/heading, agents/velocity): origins, vectors
    arrows: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    series: dict[str, float] = field(default_factory=dict)  # entity path -> value
    phi: np.ndarray | None = None


class FrameLogger:
    """Logs states and events of one run into ``rec`` (a rerun.RecordingStream).

    Colours, radii and labels are logged once, static; a tick carries only
    geometry and numbers, which is what keeps a tick of 1000 agents cheap
    (a styled call costs several times a plain one).
    """

    def __init__(self, rec: Any, scene: Scene) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.scene = scene
        n = scene.n
        self.trail_every = max(1, math.ceil(scene.ticks / TRAIL_SAMPLES))
        self.trail_len = max(2, min(TRAIL_SAMPLES + 1, TRAIL_POINTS // max(n, 1)))
        self.trail = np.zeros((0, n, 2), dtype=np.float32)
        self.formation_codes = scene.edges[:, 0] * n + scene.edges[:, 1]
        # Sensing circles are polylines (Rerun draws no translucent disks): coarser for crowds.
        self.circle_segments = 32 if n <= 200 else 16
        self.ticks_logged = 0
        self.skipped = 0  # states whose agents differ from the scenario's
        self.had_links = False  # whether the last state had message links (to clear them)
        self._log_styles()

    def _log_styles(self) -> None:
        rr, rec, scene = self.rr, self.rec, self.scene
        colors = scene.agent_colors()
        labels = list(scene.agent_ids) if scene.n <= LABEL_MAX else None
        rec.log(f"{MAP}/agents", rr.Points2D.from_fields(
            radii=0.5 * scene.collision_buffer, colors=colors, labels=labels,
            show_labels=False, draw_order=30.0), static=True)
        if scene.unicycle.any():
            rec.log(f"{MAP}/agents/heading", rr.Arrows2D.from_fields(
                radii=0.025, colors=colors[scene.unicycle], draw_order=31.0), static=True)
        if scene.velocity is not None and scene.velocity.any():
            rec.log(f"{MAP}/agents/velocity", rr.Arrows2D.from_fields(
                radii=0.02, colors=VELOCITY, draw_order=32.0), static=True)
        rec.log(f"{MAP}/sensing", rr.LineStrips2D.from_fields(
            radii=0.008, colors=SENSING, draw_order=1.0), static=True)
        rec.log(f"{MAP}/trails", rr.LineStrips2D.from_fields(
            radii=0.012, colors=np.c_[colors, np.full(scene.n, 150)], draw_order=5.0),
            static=True)
        graph = [("links", LINK, 0.012), ("escape", ESCAPE, 0.015)]
        if len(scene.edges):
            graph += [("formation", FORMATION, 0.03), ("broken", BROKEN, 0.03)]
        for name, color, radius in graph:
            rec.log(f"{MAP}/graph/{name}", rr.LineStrips2D.from_fields(
                radii=radius, colors=color, draw_order=10.0), static=True)
        rec.log(f"{MAP}/messages", rr.LineStrips2D.from_fields(
            radii=0.02, colors=(*MESSAGE, 160), draw_order=12.0), static=True)
        if scene.shape is None:
            return
        rec.log(f"{MAP}/desired", rr.Points2D.from_fields(
            radii=0.3 * scene.collision_buffer, colors=(*FORMATION, 110), draw_order=20.0),
            static=True)
        rec.log(f"{MAP}/desired/edges", rr.LineStrips2D.from_fields(
            radii=0.01, colors=(*FORMATION, 110), draw_order=19.0), static=True)

    # -- states -------------------------------------------------------------------------
    def log_state(self, msg: StateMsg) -> None:
        self.log_states([msg])

    def log_states(self, msgs: Sequence[StateMsg]) -> None:
        """Log consecutive states: one call per entity kind and tick, or, for BATCH_MIN or
        more states at once, one send_columns call per entity kind for all of them (how a
        recorder that fell behind catches up: a call costs far more than a row)."""
        frames = [self._frame(m) for m in msgs if tuple(m.agent_ids) == self.scene.agent_ids]
        self.skipped += len(msgs) - len(frames)
        if len(frames) >= BATCH_MIN:
            self._emit_columns(frames)
        else:
            for frame in frames:
                self._emit_one(frame)
        self.ticks_logged += len(frames)

    def _frame(self, msg: StateMsg) -> Frame:
        """What one state shows: geometry per entity, the series, phi."""
        scene = self.scene
        pose = np.asarray(msg.pose, dtype=np.float64).reshape(-1, 3)
        pos = pose[:, :2]
        pos32 = pos.astype(np.float32)
        frame = Frame(msg.tick, msg.t)
        frame.points["agents"] = pos32
        frame.strips["sensing"] = circles(pos32, scene.sensing_radius, self.circle_segments)
        if scene.unicycle.any():
            u = scene.unicycle
            length = 0.35 * scene.sensing_radius
            vectors = length * np.stack([np.cos(pose[u, 2]), np.sin(pose[u, 2])], axis=1)
            frame.arrows["agents/heading"] = (pos32[u], vectors.astype(np.float32))
        velocity = self._velocity(msg)
        if velocity is not None:
            v = scene.velocity
            frame.arrows["agents/velocity"] = (pos32[v], velocity.astype(np.float32))
        if msg.tick % self.trail_every == 0 or msg.tick >= scene.ticks or not len(self.trail):
            frame.strips["trails"] = self._trails(pos32)
        self._graph(frame, pos)
        if msg.links or self.had_links:  # (an empty list clears the last tick's)
            links = np.asarray(msg.links, dtype=np.intp).reshape(-1, 2)
            frame.strips["messages"] = np.stack([pos32[links[:, 0]], pos32[links[:, 1]]],
                                                axis=1)
            self.had_links = bool(msg.links)
        if scene.shape is not None:
            ghost = (scene.shape - scene.shape.mean(axis=0) + pos.mean(axis=0)).astype(np.float32)
            a, b = scene.edges[:, 0], scene.edges[:, 1]
            frame.points["desired"] = ghost
            frame.strips["desired/edges"] = np.stack([ghost[a], ghost[b]], axis=1)
        for (path, _, _), key in zip(SERIES, METRIC_KEYS, strict=True):
            value = msg.metrics.get(key)
            if value is not None and math.isfinite(value):
                frame.series[path] = value
        if msg.phi:  # empty at tick 0: no command has been applied yet
            frame.phi = np.asarray(msg.phi, dtype=np.float64)
        return frame

    def _velocity(self, msg: StateMsg) -> np.ndarray | None:
        """(V, 2): the velocity of each agent whose plant has one, as the distance it
        covers in a second; None if the state carries none."""
        v = self.scene.velocity
        if v is None or not v.any() or not msg.own \
                or not {"vx", "vy"} <= set(msg.own_names):
            return None
        own = np.asarray(msg.own, dtype=np.float64).reshape(self.scene.n, -1)
        columns = [msg.own_names.index("vx"), msg.own_names.index("vy")]
        velocity: np.ndarray = own[v][:, columns]
        return velocity

    def _trails(self, pos32: np.ndarray) -> np.ndarray:
        """Sampled past positions of each agent up to now: (N, samples, 2) strips."""
        self.trail = np.concatenate([self.trail[-(self.trail_len - 1):], pos32[None]])
        if len(self.trail) < 2:  # one point is no line yet
            return np.zeros((0, 2, 2), dtype=np.float32)
        return np.ascontiguousarray(self.trail.transpose(1, 0, 2))

    def _graph(self, frame: Frame, pos: np.ndarray) -> None:
        """Proximity edges: plain, in the escape region, formation edges, broken ones."""
        scene, n = self.scene, self.scene.n
        i, j, d = close_pairs_with_distance(pos, scene.sensing_radius)
        escape = d > scene.sensing_radius - scene.connectivity_buffer
        formation = np.isin(i * n + j, self.formation_codes)

        def segments(a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> np.ndarray:
            return np.stack([pos[a[keep]], pos[b[keep]]], axis=1).astype(np.float32)

        frame.strips["graph/links"] = segments(i, j, ~formation & ~escape)
        frame.strips["graph/escape"] = segments(i, j, escape)
        if len(scene.edges):
            frame.strips["graph/formation"] = segments(i, j, formation & ~escape)
            a, b = scene.edges[:, 0], scene.edges[:, 1]
            frame.strips["graph/broken"] = segments(
                a, b, norms(pos[b] - pos[a]) > scene.sensing_radius)

    def _emit_one(self, f: Frame) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("tick", sequence=f.tick)
        rec.set_time("sim_time", duration=f.t)
        for name, positions in f.points.items():
            rec.log(f"{MAP}/{name}", rr.Points2D(positions))
        for name, strips in f.strips.items():
            rec.log(f"{MAP}/{name}", rr.LineStrips2D(strips_arrow(strips)))
        for name, (origins, vectors) in f.arrows.items():
            rec.log(f"{MAP}/{name}", rr.Arrows2D(origins=origins, vectors=vectors))
        for path, value in f.series.items():
            rec.log(path, rr.Scalars(value))
        if f.phi is not None:
            rec.log("metrics/phi", rr.Scalars(f.phi))

    def _emit_columns(self, frames: list[Frame]) -> None:
        rr = self.rr

        def send(path: str, having: list[Frame], columns: Any) -> None:
            ticks = np.array([f.tick for f in having], dtype=np.int64)
            times = np.array([f.t for f in having], dtype=np.float64)
            self.rec.send_columns(path, indexes=[rr.TimeColumn("tick", sequence=ticks),
                                                 rr.TimeColumn("sim_time", duration=times)],
                                  columns=columns)

        for name in frames[0].points:
            data = [f.points[name] for f in frames]
            send(f"{MAP}/{name}", frames, rr.Points2D.columns(
                positions=np.concatenate(data)).partition([len(d) for d in data]))
        for name in dict.fromkeys(n for f in frames for n in f.strips):  # trails: some ticks
            having = [f for f in frames if name in f.strips]
            data = [f.strips[name] for f in having]
            send(f"{MAP}/{name}", having, rr.LineStrips2D.columns(
                strips=strips_arrow(*data)).partition([len(d) for d in data]))
        for name in dict.fromkeys(n for f in frames for n in f.arrows):
            having = [f for f in frames if name in f.arrows]
            origins = [f.arrows[name][0] for f in having]
            vectors = [f.arrows[name][1] for f in having]
            send(f"{MAP}/{name}", having, rr.Arrows2D.columns(
                origins=np.concatenate(origins), vectors=np.concatenate(vectors)).partition(
                [len(o) for o in origins]))
        for path, _, _ in SERIES:
            having = [f for f in frames if path in f.series]
            if having:
                send(path, having, rr.Scalars.columns(
                    scalars=np.array([f.series[path] for f in having])))
        with_phi = [f for f in frames if f.phi is not None]
        if with_phi:
            send("metrics/phi", with_phi, rr.Scalars.columns(
                scalars=np.stack([f.phi for f in with_phi if f.phi is not None])))

    # -- events -------------------------------------------------------------------------
    def log_event(self, msg: EventMsg) -> None:
        rec = self.rec
        rec.set_time("tick", sequence=msg.tick)
        rec.set_time("sim_time", duration=msg.t if msg.t is not None
                     else msg.tick * self.scene.dt)
        rec.log("events", self.rr.TextLog(describe(msg),
                                          level=EVENT_LEVELS.get(msg.kind, "INFO")))


def describe(msg: EventMsg) -> str:
    """One line for the text log: the kind, then the event's own fields."""
    # Not the Unix time events.jsonl stamps on each line: the recording is on simulated time.
    extra = {k: v for k, v in (msg.model_extra or {}).items() if k != "wall"}
    if msg.kind in ("edge_break", "edge_restore") and "agents" in extra:
        a, b = extra.pop("agents")
        d = extra.pop("distance", None)
        text = f"{msg.kind}: {a}–{b}" + (f" at {d:.3f} m" if isinstance(d, float) else "")
    else:
        text = msg.kind
    rest = ", ".join(f"{k}={_short(v)}" for k, v in sorted(extra.items())
                     if v not in ("", None))
    return f"{text} ({rest})" if rest else text


def _short(value: Any, limit: int = 60) -> str:
    text = str(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"
