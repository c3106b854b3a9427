"""`tether view DIR --foxglove`: a finished run served to the Foxglove app over WebSocket,
with play, pause, seek and speed (the SDK's PlaybackControl capability).

The SDK gives the protocol, not a player: the server announces the run's time range
(``playback_time_range``: serverInfo's dataStartTime and dataEndTime), hands us each
playback-control request and sends the PlaybackState we return. The player is ours: a
thread that logs tick after tick at the run's simulated times, paced by the wall clock
times the speed, broadcasting each tick's time as the server's. It starts paused at tick 0
(state 0 shown to whoever subscribes). A seek shows the state at or after the time sought
(the trails as they were then); play after the end stays ended until a seek.

The SDK calls back on its own threads: the callbacks only change the player's state under
a lock and wake it; every message is logged by the player thread, outside the lock.
"""

from __future__ import annotations

import bisect
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from foxglove import Context
from foxglove.websocket import (
    Capability,
    ChannelView,
    Client,
    PlaybackCommand,
    PlaybackControlRequest,
    PlaybackState,
    PlaybackStatus,
    ServerListener,
)

from tether_core.errors import ViewerUnavailable
from tether_recorder.foxglove.messages import nanoseconds
from tether_recorder.foxglove.publisher import Publisher
from tether_recorder.foxglove.stored import StoredTimeline
from tether_recorder.scene import Scene
from tether_world.runread import StoredRun

MIN_SPEED, MAX_SPEED = 0.01, 100.0
# The longest the player sleeps before it looks at its state again.
NAP = 0.05


@dataclass
class Position:
    """Where the player is: the next tick to log, and whether it must be shown at once."""

    tick: int = 0
    status: PlaybackStatus = field(default_factory=lambda: PlaybackStatus.Paused)
    speed: float = 1.0
    show: bool = False  # a seek: log the state at ``tick`` even while paused
    anchor: tuple[float, int] | None = None  # (wall clock, simulated ns) pacing from here


class Playback(ServerListener):
    """The server and its player thread; :meth:`close` stops both."""

    def __init__(self, run: StoredRun, bind: str, port: int) -> None:
        import foxglove

        self.timeline = StoredTimeline(run)
        self.times = [nanoseconds(float(t)) for t in run.t]
        self.context = Context()
        self.publisher = Publisher(Scene.from_scenario(run.scenario), self.context)
        self.lock = threading.Lock()
        self.at = Position(show=True)  # tick 0 at once: what a first subscriber is sent
        self.wake = threading.Event()
        self.stopped = threading.Event()
        self.topics: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.shown: int | None = None  # the tick logged last
        try:
            self.server = foxglove.start_server(
                name=f"tether {run.name}", host=bind, port=port, context=self.context,
                capabilities=[Capability.Time, Capability.PlaybackControl],
                playback_time_range=(self.times[0], self.times[-1]), server_listener=self)
        except RuntimeError as exc:  # "FoxgloveError: Failed to bind port: ..."
            raise ViewerUnavailable(f"the Foxglove server cannot listen on {bind}:{port}: "
                                    f"{exc}") from None
        self.thread = threading.Thread(target=self._play, name="foxglove-player", daemon=True)
        self.thread.start()

    # -- the SDK's threads: change the state, wake the player, return -------------------
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.topics.put(channel.topic)
        self.wake.set()

    def on_playback_control_request(self, request: PlaybackControlRequest) -> PlaybackState:
        with self.lock:
            at = self.at
            seek = request.seek_time
            if seek is not None:
                at.tick = min(bisect.bisect_left(self.times, seek), len(self.times) - 1)
                at.show = True
                if at.status == PlaybackStatus.Ended:
                    at.status = PlaybackStatus.Paused
            at.speed = min(max(float(request.playback_speed), MIN_SPEED), MAX_SPEED)
            at.anchor = None
            if at.status != PlaybackStatus.Ended:
                at.status = (PlaybackStatus.Playing
                             if request.playback_command == PlaybackCommand.Play
                             else PlaybackStatus.Paused)
            state = self._state(seek is not None, request.request_id)
        self.wake.set()
        return state

    def _state(self, did_seek: bool, request_id: str | None) -> PlaybackState:
        at = self.at
        shown = at.tick if at.show or self.shown is None else self.shown
        return PlaybackState(status=at.status, current_time=self.times[shown],
                             playback_speed=at.speed, did_seek=did_seek, request_id=request_id)

    # -- the player thread --------------------------------------------------------------
    def _play(self) -> None:
        while not self.stopped.is_set():
            self._relog()
            tick, wait, ended = self._next()
            if ended is not None:
                self.server.broadcast_playback_state(ended)
            if tick is not None:
                self._show(tick)
                continue
            self.wake.wait(wait)
            self.wake.clear()

    def _next(self) -> tuple[int | None, float, PlaybackState | None]:
        """The tick to log now (None: none yet), else how long to wait; and the state to
        broadcast when the end was reached."""
        with self.lock:
            at = self.at
            if at.show:  # a seek (or the start): that tick, playing or not
                at.show = False
                self.publisher.trails.rewind(at.tick, lambda k: self.timeline.run.pose[k])
                at.tick += 1
                return at.tick - 1, 0.0, None
            if at.status != PlaybackStatus.Playing:
                return None, NAP, None
            if at.tick >= len(self.times):
                at.status = PlaybackStatus.Ended
                return None, NAP, self._state(False, None)
            now = time.monotonic()
            if at.anchor is None:
                at.anchor = (now, self.times[at.tick])
            due = at.anchor[0] + (self.times[at.tick] - at.anchor[1]) / 1e9 / at.speed
            if due > now:
                return None, min(due - now, NAP), None
            at.tick += 1
            return at.tick - 1, 0.0, None

    def _show(self, tick: int) -> None:
        self.publisher.log_state(self.timeline.state(tick))
        for event in self.timeline.events_at(tick):
            self.publisher.log_event(event)
        self.server.broadcast_time(self.times[tick])
        self.shown = tick

    def _relog(self) -> None:
        """Answer new subscriptions with the last message of their topic; before anything
        was shown, show tick 0."""
        while True:
            try:
                topic = self.topics.get_nowait()
            except queue.Empty:
                return
            if self.shown is None:
                continue  # tick 0 is on its way
            self.publisher.relog(topic)
            self.server.broadcast_time(self.times[self.shown])

    def close(self) -> None:
        self.stopped.set()
        self.wake.set()
        self.thread.join(timeout=5.0)
        self.server.stop()


def serve(run: StoredRun, bind: str, port: int, say: Any = print) -> None:
    """Serve ``run`` until Ctrl-C or SIGTERM."""
    from tether_bus.process import exit_on_sigterm
    from tether_recorder.foxglove import announce

    playback = Playback(run, bind, port)
    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    say(f"{announce(f'ws://{host}:{playback.server.port}')}\n"
        f"Serving {run.path}: {len(playback.times)} ticks, t = "
        f"{run.t[0]:g} .. {run.t[-1]:g} s, paused at tick 0 (Ctrl-C stops it)")
    exit_on_sigterm()
    try:
        while True:
            time.sleep(0.5)  # the player and the server run on their own threads
    except KeyboardInterrupt:
        pass
    finally:
        playback.close()
