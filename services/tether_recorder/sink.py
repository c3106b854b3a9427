"""Where the recorder's states and events go: the :class:`Sink` protocol (a FrameLogger is
one), and :class:`OncePerTick`, the live recorder's sink.

The live queue, the world's history and the fill of a gap overlap; the sink, not each of
them, makes sure that every tick is logged once.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

from tether_schemas.wire import EventMsg, StateMsg


class Sink(Protocol):
    """Logs states (consecutive, in tick order) and events to Rerun."""

    def log_states(self, msgs: Sequence[StateMsg]) -> None: ...

    def log_event(self, msg: EventMsg) -> None: ...


class OncePerTick:
    """A sink in front of another that drops states at or below the last logged tick, and
    notes the world's ``run_stop`` (the recorder ends once that tick is logged)."""

    def __init__(self, inner: Sink) -> None:
        self.inner = inner
        self.last_tick = -1
        self.stop_tick: int | None = None
        self.stop_seen_at = 0.0

    def log_states(self, msgs: Sequence[StateMsg]) -> None:
        fresh = [s for s in msgs if s.tick > self.last_tick]
        if fresh:
            self.inner.log_states(fresh)
            self.last_tick = fresh[-1].tick

    def log_event(self, msg: EventMsg) -> None:
        self.inner.log_event(msg)
        if msg.kind == "run_stop":
            self.stop_tick = msg.tick
            self.stop_seen_at = time.monotonic()


class Both:
    """Two sinks fed the same states and events: the Rerun recording and a live viewer of
    another kind (tether_recorder.foxglove.live)."""

    def __init__(self, first: Sink, second: Sink) -> None:
        self.first = first
        self.second = second

    def log_states(self, msgs: Sequence[StateMsg]) -> None:
        self.first.log_states(msgs)
        self.second.log_states(msgs)

    def log_event(self, msg: EventMsg) -> None:
        self.first.log_event(msg)
        self.second.log_event(msg)
