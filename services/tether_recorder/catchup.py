"""The recorder's side of the world's history (``world/history``, tether_world.history):
ask for past states and events, and turn the replies back into the messages the live
path logs (StateMsg, EventMsg), so that both paths log exactly the same thing; and the
recorder's catch-up (:class:`CatchUp`, a part of tether_recorder.service.Recorder).
"""

from __future__ import annotations

import collections
import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from tether_bus import keys
from tether_bus.codec import WireError, decode
from tether_recorder.frames import describe
from tether_schemas.history import HistoryMsg
from tether_schemas.wire import EventMsg, StateMsg

# A history query's answer is a few MB from a local file: this only bounds a world that
# went away mid-answer.
QUERY_TIMEOUT = 30.0
# How long after the catch-up a live event equal to one the history gave is a duplicate
# (they are published as they are recorded: a duplicate arrives within milliseconds).
DEDUPE_GRACE = 2.0
REPLAY_BATCH = 200  # states per logging call, from a finished run directory


class HistoryClient:
    """Queries of one run's history on an open zenoh session."""

    def __init__(self, session: Any, run_id: str, timeout: float = QUERY_TIMEOUT) -> None:
        self.session = session
        self.key = keys.history(run_id)
        self.timeout = timeout
        self.errors: list[str] = []

    def query(self, params: dict[str, str]) -> list[HistoryMsg] | None:
        """Every reply to one query, in tick order; None when nobody answered (no world)."""
        import zenoh

        try:
            replies = list(self.session.get(
                zenoh.Selector(self.key, params), timeout=self.timeout,
                # AUTO would keep only the latest reply per key: every chunk has the same key.
                consolidation=zenoh.ConsolidationMode.NONE))
        except zenoh.ZError as exc:  # the session is closing
            self.errors.append(str(exc))
            return None
        if not replies:
            return None
        out: list[HistoryMsg] = []
        for reply in replies:
            if reply.ok is None:
                self.errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
                continue
            try:
                out.append(decode(reply.ok.payload.to_bytes(), HistoryMsg))
            except WireError as exc:
                self.errors.append(str(exc))
        return sorted(out, key=lambda m: m.first)

    def states(self, first: int, last: int | None = None) -> list[HistoryMsg] | None:
        params = {"from": str(first)} | ({} if last is None else {"to": str(last)})
        return self.query(params)

    def events(self, offset: int) -> list[HistoryMsg] | None:
        return self.query({"events": str(offset)})


def states_of(msg: HistoryMsg, agent_ids: list[str]) -> list[StateMsg]:
    """The StateMsgs of one reply, as the world published them (the same float64s)."""
    n, count = msg.agents, msg.count
    if count == 0:
        return []
    if n != len(agent_ids):
        raise WireError(f"history reply has {n} agents, the scenario {len(agent_ids)}")
    pose = np.frombuffer(msg.pose, dtype="<f8").reshape(count, n, 3)
    control = np.frombuffer(msg.control, dtype="<f8").reshape(count, n, 2)
    phi = np.frombuffer(msg.phi, dtype="<f8").reshape(count, n)
    out = []
    for i in range(count):
        tick = msg.first + i
        metrics = {k: _finite(v[i]) for k, v in msg.metrics.items()}
        # model_construct: these arrays were the world's own, validated by HistoryMsg's sizes;
        # per-number validation would cost more than logging them.
        out.append(StateMsg.model_construct(
            tick=tick, t=msg.t[i], agent_ids=agent_ids, pose=pose[i].tolist(),
            control=control[i].tolist() if tick else [], phi=phi[i].tolist() if tick else [],
            metrics=metrics))
    return out


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def events_of(msgs: list[HistoryMsg]) -> list[EventMsg]:
    return [plain(e) for m in msgs for e in m.events]


def event_key(event: EventMsg) -> tuple[int, str]:
    """What makes two events the same one in the recording: its tick and its text."""
    return event.tick, describe(event)


def plain(event: EventMsg) -> EventMsg:
    """The event without ``wall`` (the Unix time events.jsonl stamps on a line, and the
    supervisor on its events): the recording is on simulated time, and the same event
    must look the same from the history as live."""
    extra = event.model_extra or {}
    if "wall" not in extra:
        return event
    return EventMsg.model_validate({k: v for k, v in event.model_dump().items() if k != "wall"})


class CatchUp:
    """What the recorder's worker does before the live queue, and to fill a gap in it.

    Each tick is logged once (:meth:`_emit` skips ticks at or below the last logged
    one); events the history gave are counted in ``seen`` so that their live copies,
    queued before the ``dedupe_end`` marker (DEDUPE_GRACE after the catch-up), are
    skipped.
    """

    run_id: str
    run_dir: Path | None
    history: HistoryClient | None
    logger: Any  # tether_recorder.frames.FrameLogger
    queue: collections.deque[tuple[str, bytes]]
    wake: threading.Event
    stopping: bool
    seen: collections.Counter[tuple[int, str]]
    from_history: int
    caught_up: str

    def _emit(self, states: list[StateMsg]) -> None:
        raise NotImplementedError

    def _log_event(self, event: EventMsg) -> None:
        raise NotImplementedError

    def catch_up(self) -> None:
        """Every state and event the world has recorded so far, before the live queue."""
        started = time.monotonic()
        logged = self._fill(0, None)
        if logged is None:  # no world answers: not started yet, or already gone
            if self._replay_finished_run():
                self.caught_up = f"recorded from the finished run directory {self.run_dir}"
                print(f"recorder: {self.caught_up}", flush=True)
            return
        events = self._fetch_events()
        timer = threading.Timer(DEDUPE_GRACE, self._queue_marker, ("dedupe_end",))
        timer.daemon = True
        timer.start()
        if logged or events:
            self.caught_up = (f"caught up from the world's history: {logged} states, "
                              f"{events} events in {time.monotonic() - started:.2f} s")
            print(f"recorder: {self.caught_up}", flush=True)

    def _queue_marker(self, kind: str) -> None:
        self.queue.append((kind, b""))
        self.wake.set()

    def _fill(self, first: int, last: int | None) -> int | None:
        """Log the history's states first..last (None: up to the newest); the number
        logged, or None if no world answered at all."""
        assert self.history is not None
        ids = list(self.logger.scene.agent_ids)
        logged = 0
        answered = False
        while not self.stopping:
            page = self.history.states(first, last)
            if page is None:
                break
            answered = True
            try:
                states = [s for m in page for s in states_of(m, ids)]
            except WireError as exc:
                print(f"recorder: ignored a bad history reply: {exc}", flush=True)
                break
            self._emit(states)
            self.from_history += len(states)
            logged += len(states)
            if not states or not page[-1].more:
                break
            first = states[-1].tick + 1
        return logged if answered else None

    def _fetch_events(self) -> int:
        """Log every event the world has recorded; remember them against live duplicates."""
        assert self.history is not None
        offset, count = 0, 0
        while not self.stopping:
            page = self.history.events(offset)
            if not page:
                break
            for event in events_of(page):
                self.seen[event_key(event)] += 1
                self._log_event(event)
                count += 1
            offset = page[-1].events_next
            if not page[-1].more:
                break
        return count

    def _replay_finished_run(self) -> bool:
        """If our run directory holds this run, finished: record it from there."""
        from tether_recorder.offline import events_of as recorded_events
        from tether_recorder.offline import states_of as recorded_states

        d = self.run_dir
        if d is None or not all((d / f).exists() for f in ("trajectory.npz", "metrics.npz")):
            return False
        try:
            run_id = json.loads((d / "metrics.json").read_text(encoding="utf-8")).get("run_id")
        except (OSError, json.JSONDecodeError):
            return False
        if run_id != self.run_id:  # a previous run's files (--force)
            return False
        batch: list[StateMsg] = []
        for state in recorded_states(d):
            batch.append(state)
            if len(batch) == REPLAY_BATCH:
                self._emit(batch)
                batch = []
        self._emit(batch)
        for event in recorded_events(d):
            self._log_event(plain(event))
        return True
