"""`tether recorder`: subscribe to a run's world state and events, stream them to Rerun.

It never holds the world back. The zenoh callbacks only append the raw payload
to an unbounded deque; a worker thread decodes and logs, taking whatever has
queued up at once (a recorder that fell behind catches up in batches). It runs
at a lower CPU priority than the world and the agents. If it falls behind, the
queue grows and the world goes on; if it dies or is restarted, the world goes
on too (the run directory's data is the world's).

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
from tether_bus.codec import WireError, decode
from tether_bus.config import ZenohOptions, open_session
from tether_recorder.frames import FrameLogger
from tether_recorder.options import ViewerOptions
from tether_recorder.scene import Scene
from tether_schemas.wire import EventMsg, StateMsg

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

M = TypeVar("M", bound=BaseModel)
APPLICATION_ID = "tether"
# After run_stop, how long to wait for the last state if it is still in flight; after the
# world's token went away, how long the queue must stay empty (zenoh runs each callback
# subscriber on its own thread, so the token's end can overtake the last samples).
LAST_STATE_GRACE = 2.0
GONE_GRACE = 1.0
# Queue items taken and logged at once by the worker, and the pause after each batch so
# that states gather: one call per entity kind for many ticks costs a fraction of one
# call per tick (and Rerun sends to viewers every 200 ms anyway).
MAX_BATCH = 200
BATCH_INTERVAL = 0.2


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

    def __init__(self, run_id: str, logger: FrameLogger) -> None:
        self.run_id = run_id
        self.logger = logger
        self.queue: collections.deque[tuple[str, bytes]] = collections.deque()
        self.wake = threading.Event()
        self.done = threading.Event()
        self.stopping = False
        self._halt = threading.Event()
        self.reason = ""
        self.stop_tick: int | None = None
        self.stop_seen_at = 0.0
        self.gone_at: float | None = None
        self.last_tick = -1
        self.bad = 0
        self.max_backlog = 0

    # -- zenoh threads: append and return ---------------------------------------------------
    def on_state(self, sample: Any) -> None:
        self.queue.append(("state", sample.payload.to_bytes()))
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

    def _take(self) -> list[tuple[str, bytes]]:
        items: list[tuple[str, bytes]] = []
        while self.queue and len(items) < MAX_BATCH:
            items.append(self.queue.popleft())
        return items

    def _log_states(self, states: list[StateMsg]) -> None:
        if states:
            self.logger.log_states(states)
            self.last_tick = max(self.last_tick, max(s.tick for s in states))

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
        event = self._decode(kind, payload, EventMsg)
        if event is None:
            return
        self.logger.log_event(event)
        if event.kind == "run_stop":
            self.stop_tick = event.tick
            self.stop_seen_at = time.monotonic()
            self.reason = f"the run stopped at tick {event.tick}"

    def _check_end(self) -> None:
        """Done once run_stop and its tick's state are logged; or when the last state never
        comes, or the world went away without a run_stop, after a grace with nothing queued."""
        now = time.monotonic()
        if self.stop_tick is not None and (self.last_tick >= self.stop_tick or (
                not self.queue and now - self.stop_seen_at > LAST_STATE_GRACE)):
            self._finish(self.reason)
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


def record(
    scenario: Scenario, run_id: str, rrd: Path, zenoh_options: ZenohOptions,
    viewer: ViewerOptions, log_dir: Path | None = None,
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
    recorder = Recorder(run_id, FrameLogger(rec, scene))
    worker = threading.Thread(target=recorder.work, name="recorder-worker", daemon=True)
    worker.start()
    started = time.perf_counter()
    try:
        with open_session(zenoh_options) as session, \
                session.declare_subscriber(keys.state(run_id), recorder.on_state), \
                session.declare_subscriber(keys.events(run_id), recorder.on_event), \
                session.liveliness().declare_subscriber(keys.alive_all(run_id),
                                                        recorder.on_token):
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
        worker.join(timeout=5.0)
        wall = time.perf_counter() - started
        sinks.close()
        print(f"recorder: {recorder.logger.ticks_logged} ticks logged in {wall:.2f} s "
              f"(largest backlog {recorder.max_backlog}); {recorder.reason or 'ended'}",
              flush=True)
        if rrd.exists():
            print(f"recorder: recording saved to {rrd}", flush=True)
    return 0

