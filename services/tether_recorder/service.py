"""`tether recorder`: subscribe to a run's world state and events, stream them to Rerun.

It never holds the world back. The zenoh callbacks only append the raw payload
to a deque; a worker thread decodes and logs, taking whatever has queued up at
once (a recorder that fell behind catches up in batches). It runs at a lower
CPU priority than the world and the agents. If it falls behind, the queue
grows up to MAX_QUEUE_BYTES of states, then live states are dropped and the
worker takes the missing ticks from the world's history instead (memory stays
flat however long the run); if it dies or is restarted, the world goes on too
(the run directory's data is the world's).

Catch-up (tether_recorder.catchup.CatchUp): subscribed first, the worker asks the
world's history (``world/history``) for every state it has and every recorded
event, logs them, then goes on with the live queue; a live state that is not
the next tick makes it fetch the ticks in between. Each tick is logged once
(sink.OncePerTick skips states at or below the last logged tick), and live events
that the history already gave are skipped for DEDUPE_GRACE. With a finished run
directory of this run and no world to answer, it records from that directory;
with neither, it asks again for catchup.WORLD_WAIT (a new session learns of the
world's queryable only a moment after it opens). So a recorder started late, or
restarted after a crash, writes the whole run.

Lifecycle: sinks and the static scene first; then the subscribers; then the
liveliness token ``alive/recorder/recorder`` (whoever sees it knows state 0
will reach us). It ends when it has logged the world's ``run_stop`` event and
the last state, or when the world's token goes away, or on SIGTERM/Ctrl-C:
in every case the recording is flushed and closed, so the .rrd has its footer.
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from pydantic import BaseModel

from tether_bus import keys
from tether_bus.codec import decode
from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import WireError
from tether_recorder.catchup import CatchUp, HistoryClient, plain
from tether_recorder.frames import FrameLogger
from tether_recorder.options import ViewerOptions
from tether_recorder.scene import Scene
from tether_recorder.sink import Both, OncePerTick, Sink
from tether_schemas.wire import EventMsg, StateMsg

if TYPE_CHECKING:
    from tether_recorder.foxglove.live import LiveServer
    from tether_schemas.scenario import Scenario

M = TypeVar("M", bound=BaseModel)
APPLICATION_ID = "tether"
# After run_stop, how long to wait for the last state if it is still in flight; after the
# world's token went away, how long the queue must stay empty (zenoh runs each callback
# subscriber on its own thread, so the token's end can overtake the last samples).
LAST_STATE_GRACE = 2.0
GONE_GRACE = 1.0
# How long after the catch-up a live event equal to one the history gave is a duplicate
# (they are published as they are recorded: a duplicate arrives within milliseconds).
DEDUPE_GRACE = 2.0
# Queue items taken and logged at once by the worker, and the pause after each batch so
# that states gather: one call per entity kind for many ticks costs a fraction of one
# call per tick (and Rerun sends to viewers every 200 ms anyway).
MAX_BATCH = 200
BATCH_INTERVAL = 0.2
# Live states queued beyond this are dropped (and later fetched from the world's history),
# and a batch takes at most MAX_BATCH_BYTES: the recorder's memory does not grow with the
# run, whatever the number of agents.
MAX_QUEUE_BYTES = 64 * 1024 * 1024
MAX_BATCH_BYTES = 8 * 1024 * 1024


def new_recording(run_id: str, scene: Scene) -> tuple[Any, Any]:
    """The recording stream of a run (application "tether", recording id = the run id)
    and its default blueprint."""
    import rerun as rr

    from tether_recorder.blueprint import default_blueprint

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=run_id)
    rec.send_recording_name(f"{scene.name} ({run_id})")
    return rec, default_blueprint(scene)


class Recorder:
    """The queue between zenoh's threads and the logging worker."""

    def __init__(self, run_id: str, logger: FrameLogger, run_dir: Path | None = None,
                 also: Sink | None = None) -> None:
        self.run_id = run_id
        self.logger = logger
        # ``also``: a live viewer beside the recording (--viewer foxglove), fed the same.
        self.sink = OncePerTick(logger if also is None else Both(logger, also))
        self.run_dir = run_dir  # for a run that finished before we came
        self.catchup: CatchUp | None = None  # set once the session is open: attach()
        self.queue: collections.deque[tuple[str, bytes]] = collections.deque()
        self.bytes_in = 0  # of queued states; written by on_state only
        self.bytes_out = 0  # written by the worker only
        self.dropped = 0
        self.wake = threading.Event()
        self.done = threading.Event()
        self.stopping = False
        self._halt = threading.Event()
        self.reason = ""
        self.gone_at: float | None = None
        self.bad = 0
        self.max_backlog = 0

    def attach(self, history: HistoryClient) -> None:
        """The world's history, for the catch-up and for gaps in the live queue."""
        self.catchup = CatchUp(history, self.sink, list(self.logger.scene.agent_ids),
                               self._halt, self.run_dir)

    @property
    def from_history(self) -> int:
        return self.catchup.from_history if self.catchup is not None else 0

    # -- zenoh threads: append and return ---------------------------------------------------
    def on_state(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        if self.catchup is not None and self.bytes_in - self.bytes_out > MAX_QUEUE_BYTES:
            self.dropped += 1  # the worker fetches it from the history when it gets there
            return
        self.bytes_in += len(payload)
        self.queue.append(("state", payload))
        self.wake.set()

    def on_event(self, sample: Any) -> None:
        self.queue.append(("event", sample.payload.to_bytes()))
        self.wake.set()

    def on_token(self, sample: Any) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE and \
                keys.parse_alive(self.run_id, str(sample.key_expr)) == ("world", "world"):
            self.queue.append(("world_gone", b""))
            self.wake.set()

    # -- the worker ---------------------------------------------------------------------
    def work(self) -> None:
        """Decode and log until the run is over or :meth:`stop` is called.

        Whatever is queued is taken at once (up to MAX_BATCH): consecutive states are
        logged together. Between batches it pauses BATCH_INTERVAL: the CPU the recorder
        does not use is the world's and the agents' (on a 2-core machine, logging the
        UF run tick by tick cost the world ~20% of its ticks/s).
        """
        self._catch_up()
        while not self.stopping and not self.done.is_set():
            items = self._take()
            if not items:
                self._check_end()
                self.wake.clear()
                if not self.queue:
                    self.wake.wait(0.2)
                continue
            self.max_backlog = max(self.max_backlog, len(items) + len(self.queue))
            states: list[StateMsg] = []
            for kind, payload in items:
                if kind == "state":
                    state = self._decode(kind, payload, StateMsg)
                    if state is not None:
                        states.append(state)
                    continue
                self._log_states(states)
                states = []
                self._handle(kind, payload)
            self._log_states(states)
            self._check_end()
            if len(self.queue) < MAX_BATCH and not self.done.is_set():
                self._halt.wait(BATCH_INTERVAL)

    def _catch_up(self) -> None:
        """What the world has recorded, before the live queue. The live copies of the
        history's events are skipped until a marker queued DEDUPE_GRACE later: only the
        queue orders them against the live events."""
        if self.catchup is not None and self.catchup.run():
            timer = threading.Timer(DEDUPE_GRACE, self._queue_marker, ("dedupe_end",))
            timer.daemon = True
            timer.start()

    def _queue_marker(self, kind: str) -> None:
        self.queue.append((kind, b""))
        self.wake.set()

    def _take(self) -> list[tuple[str, bytes]]:
        items: list[tuple[str, bytes]] = []
        taken = 0
        while self.queue and len(items) < MAX_BATCH and taken < MAX_BATCH_BYTES:
            item = self.queue.popleft()
            if item[0] == "state":
                taken += len(item[1])
            items.append(item)
        self.bytes_out += taken
        return items

    # -- logging ------------------------------------------------------------------------
    def _log_states(self, states: list[StateMsg]) -> None:
        """Live states: skip ticks already logged; fetch the ones missing before a state."""
        sink = self.sink
        fresh: list[StateMsg] = []
        for state in states:
            top = fresh[-1].tick if fresh else sink.last_tick
            if state.tick <= top:
                continue
            if state.tick > top + 1 and self.catchup is not None:
                sink.log_states(fresh)
                fresh = []
                self.catchup.fill(sink.last_tick + 1, state.tick - 1)
                if sink.last_tick + 1 < state.tick:
                    print(f"recorder: ticks {sink.last_tick + 1}-{state.tick - 1} are missing "
                          "(the world's history did not give them)", flush=True)
            fresh.append(state)
        sink.log_states(fresh)

    def _decode(self, kind: str, payload: bytes, model: type[M]) -> M | None:
        try:
            return decode(payload, model)
        except WireError as exc:
            self.bad += 1
            if self.bad <= 3:
                print(f"recorder: ignored a malformed {kind} message: {exc}", flush=True)
            return None

    def _handle(self, kind: str, payload: bytes) -> None:
        """An event, or the world's token going away."""
        if kind == "world_gone":
            self.gone_at = time.monotonic()
            return
        if kind == "dedupe_end":
            if self.catchup is not None:  # always: only a catch-up queues it
                self.catchup.forget_events()
            return
        event = self._decode(kind, payload, EventMsg)
        if event is None:
            return
        event = plain(event)
        if self.catchup is not None and self.catchup.duplicate(event):
            return  # the history gave it already
        self.sink.log_event(event)

    def _check_end(self) -> None:
        """Done once run_stop and its tick's state are logged; or when the last state never
        comes, or the world went away without a run_stop, after a grace with nothing queued."""
        now, sink = time.monotonic(), self.sink
        if sink.stop_tick is not None and (sink.last_tick >= sink.stop_tick or (
                not self.queue and now - sink.stop_seen_at > LAST_STATE_GRACE)):
            self._finish(f"the run stopped at tick {sink.stop_tick}")
        elif self.gone_at is not None and not self.queue and now - self.gone_at > GONE_GRACE:
            self._finish("the world service went away without a run_stop")

    def _finish(self, reason: str) -> None:
        self.reason = reason
        self.done.set()

    def stop(self) -> None:
        self.stopping = True
        self._halt.set()
        self.wake.set()


# The recorder's nice increment: below the world and the agents, yet never starved.
NICE = 10


def _yield_cpu() -> None:
    """Let the world and the agents go first: the recorder catches up from its queue.

    Called before any thread exists, so that zenoh's and Rerun's threads inherit it.
    (SCHED_IDLE measured no better on 2 cores, and could starve the recording on a
    machine that is busy with other work.)
    """
    import contextlib

    with contextlib.suppress(AttributeError, OSError):
        os.nice(NICE)


def _open_foxglove(viewer: ViewerOptions, scene: Scene, run_id: str) -> LiveServer | None:
    """--viewer foxglove: the live server (tether_recorder.foxglove.live), or None with a
    warning when it cannot be had; the recording goes on either way."""
    if not viewer.foxglove:
        return None
    from tether_recorder.foxglove import SDK_MISSING, sdk_available

    if not sdk_available():
        print(f"recorder: viewer mode 'foxglove' unavailable: {SDK_MISSING}", flush=True)
        return None
    from tether_recorder.foxglove.live import open_live

    live, lines = open_live(scene, run_id, viewer.bind, viewer.foxglove_port)
    for line in lines:
        print(line, flush=True)
    return live


def record(
    scenario: Scenario, run_id: str, rrd: Path, zenoh_options: ZenohOptions,
    viewer: ViewerOptions, log_dir: Path | None = None, run_dir: Path | None = None,
) -> int:
    """Run the recorder service until the run ends or SIGTERM; 0 when the file is valid."""
    from tether_recorder.scene import log_scene
    from tether_recorder.viewer import open_sinks

    _yield_cpu()
    if not sys.stdout.isatty():  # a log file: no colour codes from Rerun's Rust logging
        os.environ.setdefault("NO_COLOR", "1")
    scene = Scene.from_scenario(scenario)
    rec, blueprint = new_recording(run_id, scene)
    sinks = open_sinks(rec, rrd, viewer, log_dir)
    for line in sinks.messages:
        print(line, flush=True)
    if not rec.is_enabled():  # RERUN=off: every call is a no-op, but this one raises
        print("recorder: Rerun is disabled (RERUN=off); nothing is recorded", flush=True)
    else:
        rec.send_blueprint(blueprint)
    log_scene(rec, scene)
    live = _open_foxglove(viewer, scene, run_id)
    recorder = Recorder(run_id, FrameLogger(rec, scene), run_dir, also=live)
    worker = threading.Thread(target=recorder.work, name="recorder-worker", daemon=True)
    started = time.perf_counter()
    try:
        with open_session(zenoh_options) as session, \
                session.declare_subscriber(keys.state(run_id), recorder.on_state), \
                session.declare_subscriber(keys.events(run_id), recorder.on_event), \
                session.liveliness().declare_subscriber(keys.alive_all(run_id),
                                                        recorder.on_token):
            # Subscribed first, then the history: no tick falls between the two.
            recorder.attach(HistoryClient(session, run_id))
            worker.start()
            token = session.liveliness().declare_token(keys.alive(run_id, "recorder", "recorder"))
            try:
                while not recorder.done.wait(0.5):  # interruptible: SIGTERM raises SystemExit
                    pass
            finally:
                token.undeclare()
    except (SystemExit, KeyboardInterrupt):
        recorder.reason = "stopped by a signal"
        raise
    finally:
        recorder.stop()
        if worker.is_alive():
            worker.join(timeout=5.0)
        wall = time.perf_counter() - started
        try:
            sinks.close()
        finally:
            if live is not None:
                live.close(viewer.linger)
        extra = (f", {recorder.from_history} from the world's history"
                 if recorder.from_history else "")
        extra += f", {recorder.dropped} live states dropped" if recorder.dropped else ""
        print(f"recorder: {recorder.logger.ticks_logged} ticks logged in {wall:.2f} s "
              f"(largest backlog {recorder.max_backlog}{extra}); {recorder.reason or 'ended'}",
              flush=True)
        if rrd.exists():
            print(f"recorder: recording saved to {rrd}", flush=True)
    return 0

