"""The topics of a run on the SDK channels of one Context: the same for the live server, the
playback of a finished run and the MCAP file, so that all three look the same in Foxglove.

| topic | schema | when |
|---|---|---|
| ``/world/map/static`` | foxglove.SceneUpdate | once, at t = 0 (and to every new subscriber) |
| ``/world/map`` | foxglove.SceneUpdate | every tick |
| ``/world/map/trails`` | foxglove.SceneUpdate | every few ticks |
| ``/world/agents/poses`` | foxglove.PosesInFrame | every tick (channel metadata ``agent_ids``) |
| ``/metrics`` | tether.Metrics (JSON Schema) | every tick |
| ``/events`` | foxglove.Log | per event |

A message is built only for a channel that has a sink (a subscribed client, an open
file): a live server nobody watches costs a few numpy operations per tick. The last
message of each topic can be logged again (:meth:`Publisher.relog`): the SDK keeps none
for a client that subscribes later.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from foxglove import Channel, Context
from foxglove.channels import LogChannel, PosesInFrameChannel, SceneUpdateChannel

from tether_recorder.foxglove.messages import (
    METRICS_SCHEMA,
    SceneMessages,
    Trails,
    log,
    metrics,
    nanoseconds,
)
from tether_recorder.scene import Scene
from tether_schemas.wire import EventMsg, StateMsg

TOPIC_STATIC = "/world/map/static"
TOPIC_MAP = "/world/map"
TOPIC_TRAILS = "/world/map/trails"
TOPIC_POSES = "/world/agents/poses"
TOPIC_METRICS = "/metrics"
TOPIC_EVENTS = "/events"
TOPICS = (TOPIC_STATIC, TOPIC_MAP, TOPIC_TRAILS, TOPIC_POSES, TOPIC_METRICS, TOPIC_EVENTS)


class Publisher:
    """Logs states and events of one run on the channels of ``context``."""

    def __init__(self, scene: Scene, context: Context) -> None:
        self.scene = scene
        self.messages = SceneMessages(scene)
        self.trails = Trails(scene)
        self.static = SceneUpdateChannel(TOPIC_STATIC, context=context)
        self.map = SceneUpdateChannel(TOPIC_MAP, context=context)
        self.trail = SceneUpdateChannel(TOPIC_TRAILS, context=context)
        self.poses = PosesInFrameChannel(TOPIC_POSES, context=context,
                                         metadata={"agent_ids": ",".join(scene.agent_ids)})
        self.metrics = Channel(TOPIC_METRICS, schema=METRICS_SCHEMA, context=context)
        self.events = LogChannel(TOPIC_EVENTS, context=context)
        self.count = 0  # messages logged
        # The last state, its links and log time: what a new subscriber is sent.
        self.latest: tuple[StateMsg, np.ndarray | None, int] | None = None
        self.trails_at: int | None = None  # log time of the latest trail sample
        self.had_links = False  # the last state's message links (a state without clears them)

    def log_static(self, ns: int = 0) -> None:
        if self.static.has_sinks():
            self.static.log(self.messages.static(ns), log_time=ns)
            self.count += 1

    def log_state(self, state: StateMsg) -> None:
        """One state: its scene (with the links of its messages, StateMsg.links, as the
        Rerun view: drawn while there are some), trails (on a sample), poses and metrics."""
        ns = nanoseconds(state.t)
        xyt = np.asarray(state.pose, dtype=np.float64).reshape(-1, 3)
        links = np.asarray(state.links, dtype=np.intp).reshape(-1, 2) \
            if state.links or self.had_links else None
        self.had_links = bool(state.links)
        self.latest = (state, links, ns)
        if self.trails.add(state.tick, xyt[:, :2]):
            self.trails_at = ns
            self._trails(ns)
        self._state(self.latest, xyt, (self.map, self.poses, self.metrics))

    def _state(self, latest: tuple[StateMsg, np.ndarray | None, int], xyt: np.ndarray,
               channels: tuple[Any, ...]) -> None:
        state, links, ns = latest
        builders: dict[Any, Callable[[], Any]] = {
            self.map: lambda: self.messages.map(ns, xyt, links),
            self.poses: lambda: self.messages.poses(ns, xyt),
            self.metrics: lambda: metrics(state),
        }
        for channel in channels:
            if channel.has_sinks():
                channel.log(builders[channel](), log_time=ns)
                self.count += 1

    def _trails(self, ns: int) -> None:
        if self.trail.has_sinks():
            self.trail.log(self.messages.trails(ns, self.trails), log_time=ns)
            self.count += 1

    def log_event(self, event: EventMsg) -> None:
        if self.events.has_sinks():
            ns, msg = log(event, self.scene.dt)
            self.events.log(msg, log_time=ns)
            self.count += 1

    def relog(self, topic: str) -> None:
        """Log the last message of ``topic`` again (for a client that just subscribed: every
        subscriber gets it, the same message at the same log time)."""
        if topic == TOPIC_STATIC:  # at the current time: a live client's clock is past 0
            self.log_static(self.latest[2] if self.latest is not None else 0)
        elif topic == TOPIC_TRAILS and self.trails_at is not None:
            self._trails(self.trails_at)
        elif self.latest is not None:
            channel = {TOPIC_MAP: self.map, TOPIC_POSES: self.poses,
                       TOPIC_METRICS: self.metrics}.get(topic)
            if channel is not None:
                xyt = np.asarray(self.latest[0].pose, dtype=np.float64).reshape(-1, 3)
                self._state(self.latest, xyt, (channel,))
