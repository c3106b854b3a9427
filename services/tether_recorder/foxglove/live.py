"""``--viewer foxglove``: a Foxglove WebSocket server in the recorder's process, streaming the
run as the recorder logs it, on the run's simulated time.

It is a sink of the recorder (tether_recorder.sink.Sink) beside the Rerun one: the same
states and events, in the same batches, from the same worker thread, so it never holds the
world back (a viewer that falls behind loses the oldest messages of its queue, the SDK's
policy; the world never waits). Each state is logged with its simulated time as log time,
and that time is broadcast as the server's time (the SDK's Time capability).

The SDK keeps no message for a client that subscribes later, so every subscription is
answered with the last message of its topic (the static scene, the current state): a
viewer that connects mid-run sees the picture at once. The SDK calls ``on_subscribe`` on
its own thread; that only queues the topic, and a thread of ours logs it again under the
lock the worker logs under, so nothing is ever logged out of order or from the SDK's
callback.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Sequence
from typing import Any

from foxglove import Context
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from tether_core.errors import ViewerUnavailable
from tether_recorder.foxglove.messages import nanoseconds
from tether_recorder.foxglove.publisher import Publisher
from tether_recorder.scene import Scene
from tether_schemas.wire import EventMsg, StateMsg

# Outgoing messages buffered per client (the SDK drops the oldest beyond): about five per
# tick, so some seconds of a fast run however the client reads.
BACKLOG = 1024


class Relogger(ServerListener):
    """Answers each subscription with the last message of its topic, on a thread of ours."""

    def __init__(self, publisher: Publisher, lock: threading.Lock) -> None:
        self.publisher = publisher
        self.lock = lock
        self.server: Any = None  # set once started: for the time of the relogged state
        self.topics: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._relog, name="foxglove-relog", daemon=True)
        self.thread.start()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.topics.put(channel.topic)  # the SDK's thread: queue it and return

    def _relog(self) -> None:
        while (topic := self.topics.get()) is not None:
            with self.lock:
                self.publisher.relog(topic)
                latest = self.publisher.latest
                if latest is not None and self.server is not None:
                    self.server.broadcast_time(latest[2])

    def stop(self) -> None:
        self.topics.put(None)
        self.thread.join(timeout=5.0)


class LiveServer:
    """The server, as a recorder sink: ``log_states``, ``log_event``, ``close``."""

    def __init__(self, scene: Scene, run_id: str, bind: str, port: int,
                 backlog: int = BACKLOG) -> None:
        import foxglove

        self.scene = scene
        self.context = Context()  # its own: what is logged again goes to viewers only
        self.lock = threading.Lock()
        self.publisher = Publisher(scene, self.context)
        self.listener = Relogger(self.publisher, self.lock)
        try:
            self.server = foxglove.start_server(
                name=f"tether {run_id}", host=bind, port=port, context=self.context,
                capabilities=[Capability.Time], server_listener=self.listener,
                message_backlog_size=backlog)
        except RuntimeError as exc:  # "FoxgloveError: Failed to bind port: ..."
            self.listener.stop()
            raise ViewerUnavailable(f"the Foxglove server cannot listen on {bind}:{port}: "
                                    f"{exc}") from None
        self.listener.server = self.server
        self.host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
        self.ticks = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.server.port}"

    def log_states(self, msgs: Sequence[StateMsg]) -> None:
        with self.lock:
            for state in msgs:
                if tuple(state.agent_ids) != self.scene.agent_ids:
                    continue  # as FrameLogger: not this scenario's agents
                self.publisher.log_state(state)
                self.server.broadcast_time(nanoseconds(state.t))
                self.ticks += 1

    def log_event(self, msg: EventMsg) -> None:
        with self.lock:
            self.publisher.log_event(msg)

    def close(self, linger: float = 0.0, say: Any = print) -> None:
        """Serve ``linger`` seconds more (late viewers still get the last state), then stop."""
        try:
            if linger > 0:
                say(f"recorder: Foxglove serving {linger:g} s more at {self.url} "
                    "(Ctrl-C ends it)")
                end = time.monotonic() + linger
                while time.monotonic() < end:
                    time.sleep(min(0.2, max(0.0, end - time.monotonic())))  # a wait, not a sync
        finally:
            self.server.stop()
            self.listener.stop()


def open_live(scene: Scene, run_id: str, bind: str, port: int,
              ) -> tuple[LiveServer | None, list[str]]:
    """The live server, or None and a warning (the run goes on without it)."""
    try:
        server = LiveServer(scene, run_id, bind, port)
    except ViewerUnavailable as exc:
        return None, [f"recorder: viewer mode 'foxglove' unavailable: {exc}. "
                      "Recording to the file only."]
    return server, []  # the recorder says how to reach it (ViewerOptions.announce)
