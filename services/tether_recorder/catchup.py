"""The recorder's side of the world's history (``world/history``, tether_world.history):
ask for past states and events, and turn the replies back into the messages the live
path logs (StateMsg, EventMsg), so that both paths log exactly the same thing; and the
recorder's catch-up (:class:`CatchUp`: a history client and a sink, used by
tether_recorder.service.Recorder).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_bus import keys
from tether_bus.codec import decode
from tether_core.errors import RunDirectoryError, WireError
from tether_recorder.frames import describe
from tether_recorder.replay import replay
from tether_recorder.sink import Sink
from tether_schemas.history import HistoryMsg
from tether_schemas.wire import EventMsg, StateMsg

if TYPE_CHECKING:
    from tether_world.runread import StoredRun

# A history query's answer is a few MB from a local file: this only bounds a world that
# went away mid-answer.
QUERY_TIMEOUT = 30.0
# A session learns of the world's queryable only some milliseconds after zenoh.open
# returns; a query before that finds nobody and returns at once (a peer connected to a
# router: about half of the queries made right after open). So an unanswered first query
# is asked again, every WORLD_RETRY for WORLD_WAIT, before the recorder decides that there
# is no world (not started yet, or gone).
WORLD_WAIT = 2.0
WORLD_RETRY = 0.05


class HistoryClient:
    """Queries of one run's history on an open zenoh session."""

    def __init__(self, session: Any, run_id: str, timeout: float = QUERY_TIMEOUT) -> None:
        self.session = session
        self.run_id = run_id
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
    """Everything the world has recorded, from its history into a sink: before the live
    queue (:meth:`run`), and to fill a gap in it (:meth:`fill`).

    The events it logged are counted in ``seen``, so that their live copies are skipped
    (:meth:`duplicate`) until the recorder calls :meth:`forget_events`. ``halt`` set: it
    stops asking.
    """

    def __init__(self, history: HistoryClient, sink: Sink, agent_ids: list[str],
                 halt: threading.Event, run_dir: Path | None = None) -> None:
        self.history = history
        self.sink = sink
        self.agent_ids = agent_ids
        self.halt = halt
        self.run_dir = run_dir  # for a run that finished before we came
        self.seen: collections.Counter[tuple[int, str]] = collections.Counter()
        self.from_history = 0

    def run(self) -> bool:
        """Every state and event the world has recorded so far; True when a world answered
        (its events are then in ``seen``)."""
        started = time.monotonic()
        logged = self.fill(0, None)
        if logged is None and self._finished_run() is None:
            logged = self._ask_again()
        if logged is None:  # no world answers: not started yet, or gone
            self._replay_finished_run()
            return False
        events = self._fetch_events()
        if logged or events:
            print(f"recorder: caught up from the world's history: {logged} states, "
                  f"{events} events in {time.monotonic() - started:.2f} s", flush=True)
        return True

    def _ask_again(self) -> int | None:
        """The first fill, repeated while nobody answers, for WORLD_WAIT at most."""
        deadline = time.monotonic() + WORLD_WAIT
        while time.monotonic() < deadline and not self.halt.wait(WORLD_RETRY):
            logged = self.fill(0, None)
            if logged is not None:
                return logged
        return None

    def fill(self, first: int, last: int | None) -> int | None:
        """Log the history's states first..last (None: up to the newest); the number
        logged, or None if no world answered at all."""
        logged = 0
        answered = False
        while not self.halt.is_set():
            page = self.history.states(first, last)
            if page is None:
                break
            answered = True
            try:
                states = [s for m in page for s in states_of(m, self.agent_ids)]
            except WireError as exc:
                print(f"recorder: ignored a bad history reply: {exc}", flush=True)
                break
            self.sink.log_states(states)
            self.from_history += len(states)
            logged += len(states)
            if not states or not page[-1].more:
                break
            first = states[-1].tick + 1
        return logged if answered else None

    def _fetch_events(self) -> int:
        """Log every event the world has recorded; remember them against live duplicates."""
        offset, count = 0, 0
        while not self.halt.is_set():
            page = self.history.events(offset)
            if not page:
                break
            for event in events_of(page):
                self.seen[event_key(event)] += 1
                self.sink.log_event(event)
                count += 1
            offset = page[-1].events_next
            if not page[-1].more:
                break
        return count

    def duplicate(self, event: EventMsg) -> bool:
        """Whether a live event is a copy of one the history gave (then it is counted off)."""
        key = event_key(event)
        if self.seen[key] > 0:
            self.seen[key] -= 1
            return True
        return False

    def forget_events(self) -> None:
        self.seen.clear()

    def _finished_run(self) -> StoredRun | None:
        """Our run directory, if it holds this run, finished."""
        from tether_world.runread import read_run  # not on the live recorder's start-up

        if self.run_dir is None:
            return None
        try:
            run = read_run(self.run_dir)
        except RunDirectoryError:  # not finished (or not a run directory at all)
            return None
        return run if run.run_id == self.history.run_id else None  # else a previous run's

    def _replay_finished_run(self) -> None:
        run = self._finished_run()
        if run is not None:
            replay(run, self.sink)
            print(f"recorder: recorded from the finished run directory {run.path}", flush=True)
