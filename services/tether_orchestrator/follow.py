"""Following a run on the bus to its end: the one loop of `tether run` (distributed, with
its own processes), `tether run --attach` and tether-deploy (services started
elsewhere).

A :class:`Follower`, on an open session, watches the run's liveliness tokens, states and
events (a :class:`Watch`), waits for the services' tokens, publishes ``start`` and
follows the run: progress at every state, until the world is done. What only the bus
can tell is the follower's own: the world's run_stop or the loss of its token end the
run; the loss of a service it waited for (:meth:`Follower.wait_for`) is a reason to
stop it, the recorder's only a warning; no state 0 in time is a reason too. An
orchestrator that knows more (its own processes) says so through a :class:`Side`.

A reason to stop, or Ctrl-C (re-raised), publishes ``stop`` and waits for the world to
end the run; Ctrl-C only from the start (or within :meth:`Follower.interruptible`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

from tether_bus import keys
from tether_bus.codec import decode, pack, tick_of_state
from tether_core.errors import DeployError, SimulationError, WireError
from tether_orchestrator.starters import RECORDER, Children
from tether_schemas.wire import EventMsg

# progress(tick, ticks, note): note is "paused" while an operator holds the clock.
Progress = Callable[[int, int, str], None]
Say = Callable[[str], None]
WORLD_TOKEN, RECORDER_TOKEN = "world/world", "recorder/recorder"
POLL_S = 0.05  # between looks at what no sample announces: processes, deadlines
# How long to wait for the end once the world was told to stop, and for run_stop once the
# world's token went away (it is sent before the token goes).
STOP_GRACE_S = 10.0
END_GRACE_S = 2.0
INTERRUPTED = "interrupted (Ctrl-C)"
# Seen when peers on different machines listen only on loopback (the default):
# the router does not forward between peers, so the world never hears the agents.
NO_FIRST_STATE = (
    "the world did not start the clock: it has not seen every agent's liveliness token on "
    "its own links. In peer mode across machines every service must listen on an address "
    "the others reach (-l tcp/ADDRESS:0), or use -m client")


@dataclass
class Watch:
    """What the orchestrator learns from the bus: who is alive, how far the world got."""

    run_id: str
    alive: set[str] = field(default_factory=set)
    gone: set[str] = field(default_factory=set)
    tick: int = 0
    first_state: bool = False  # has the world published state 0 yet?
    changed: threading.Event = field(default_factory=threading.Event)
    stop: dict[str, Any] | None = None  # the world's run_stop event, once it came
    paused: bool = False  # an operator holds the clock (tether ctl)

    def on_token(self, sample: Any) -> None:
        import zenoh

        parsed = keys.parse_alive(self.run_id, str(sample.key_expr))
        if parsed is None:
            return
        name = f"{parsed[0]}/{parsed[1]}"
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(name)
        else:
            self.alive.discard(name)
            self.gone.add(name)
        self.changed.set()

    def on_state(self, sample: Any) -> None:
        self.first_state = True
        tick = tick_of_state(sample.payload.to_bytes())  # the tick only: no pose validated
        if tick is None:
            return
        self.tick = tick
        self.changed.set()

    def on_event(self, sample: Any) -> None:
        """Of the events, the world's run_stop (the end of the run) and an operator's pause
        and resume (for the progress bar) matter here."""
        try:
            event = decode(sample.payload.to_bytes(), EventMsg)
        except WireError:
            return
        if event.kind in ("paused", "resumed", "stepped"):
            self.paused = event.kind == "paused"
            self.changed.set()
        if event.kind == "run_stop":
            self.stop = event.model_dump()
            self.changed.set()

    def over(self, ticks: int) -> bool:
        """Has the world ended the run (of ``ticks`` ticks)?

        Yes once it has published the state of the last tick (it awaits no command after
        it) or its run_stop (which also ends a run stopped early). Agent processes exit by
        themselves on run_stop, so from then on an agent process that ends has not died:
        the supervisor reports no death and restarts nothing. The last state leaves the
        world before run_stop, so it is normally seen before any agent has exited; an
        agent that is still quicker than us exits with 0, which the supervisor does not
        take for a death either (tether_orchestrator.supervisor).
        """
        return self.stop is not None or self.tick >= ticks


class Side(Protocol):
    """What an orchestrator knows of its run beyond the bus (`tether run`: its processes)."""

    def world_done(self) -> bool:
        """The world has ended (instead of: run_stop came, or its token went)."""

    def reason(self) -> str:
        """A reason to stop the run now, or "" (besides the bus's own)."""

    def settle(self, timeout: float) -> None:
        """Wait up to ``timeout`` for the world to end, after it was told to stop (instead
        of: for its run_stop)."""


class Follower:
    """One run followed on an open session. Use as a context manager: the subscribers are
    declared on entry (before any wait, so that no token and no run_stop is missed) and
    undeclared on exit."""

    def __init__(self, session: Any, run_id: str, say: Say | None = None) -> None:
        self.session = session
        self.run_id = run_id
        self.say: Say = say or (lambda _: None)
        self.watch = Watch(run_id)
        self.needed: set[str] = set()  # whom the run needs: the loss of one stops it
        self.started_at = time.perf_counter()
        self._interrupted = False
        self._handles: list[Any] = []

    def __enter__(self) -> Follower:
        s, watch = self.session, self.watch
        self.control = s.declare_publisher(keys.control(self.run_id))
        self._handles = [
            s.liveliness().declare_subscriber(keys.alive_all(self.run_id), watch.on_token,
                                              history=True),
            s.declare_subscriber(keys.state(self.run_id), watch.on_state),
            s.declare_subscriber(keys.events(self.run_id), watch.on_event),
        ]
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for handle in self._handles:
            handle.undeclare()

    def wait_for(self, expected: set[str], timeout: float,
                 children: Children | None = None) -> None:
        """Until every ``role/id`` in ``expected`` is alive, which the run then needs;
        SimulationError names the missing. ``children``, if given, is asked for dead
        processes meanwhile (tether-deploy's checks the services on their hosts)."""
        self.needed |= expected
        try:
            await_tokens(self.watch, expected, children or Children(Path()), timeout, self.say)
        except DeployError:  # a service its host says is dead: named there already
            raise
        except SimulationError as exc:
            raise SimulationError(
                f"{exc} Were they started with --run {self.run_id} and the same zenoh "
                "endpoints (-m/-e) as this orchestrator?") from None

    def follow(self, ticks: int, progress: Progress | None = None, *,
               first_state_timeout: float | None = None, side: Side | None = None,
               grace: float = STOP_GRACE_S) -> str:
        """Start the clock and follow the run (of ``ticks`` ticks) until the world is done;
        the reason it was stopped for, or "" if it ended by itself. A stopped run's end
        is awaited for ``grace`` s at most (the caller finds out whether it came)."""
        first_by = None if first_state_timeout is None else time.monotonic() + (
            first_state_timeout)
        watch = self.watch
        with self.interruptible(side, grace):
            self.control.put(pack({"kind": "start", "reason": ""}))
            while not (side.world_done() if side else self._world_done()):
                if progress is not None:
                    progress(watch.tick, ticks, "paused" if watch.paused else "")
                reason = self._reason(first_by) or (side.reason() if side else "")
                if reason:
                    self.stop(reason, side, grace)
                    return reason
                watch.changed.clear()
                watch.changed.wait(POLL_S)
            self._settle(side, END_GRACE_S)
            if progress is not None:
                progress(watch.tick, ticks, "")
        return ""

    def stop(self, reason: str, side: Side | None = None,
             grace: float = STOP_GRACE_S) -> None:
        """Ask the world to end the run with ``reason``; wait for it, ``grace`` s at most."""
        self.control.put(pack({"kind": "stop", "reason": reason}))
        self._settle(side, grace)

    @contextmanager
    def interruptible(self, side: Side | None = None,
                      grace: float = STOP_GRACE_S) -> Iterator[None]:
        """Ctrl-C within: stop the run (once) as interrupted, wait for its end, re-raise."""
        try:
            yield
        except KeyboardInterrupt:
            if not self._interrupted:
                self._interrupted = True
                self.stop(INTERRUPTED, side, grace)
            raise

    # -- what the bus tells -----------------------------------------------------------
    def _world_done(self) -> bool:
        return self.watch.stop is not None or WORLD_TOKEN in self.watch.gone

    def _reason(self, first_by: float | None) -> str:
        """No state 0 in time, or a needed service's token gone; the recorder's: a warning."""
        watch = self.watch
        if first_by is not None and not watch.first_state and time.monotonic() > first_by:
            return NO_FIRST_STATE
        if RECORDER_TOKEN in watch.gone & self.needed:
            self.needed.discard(RECORDER_TOKEN)
            self.say(f"The recorder's liveliness token went away at tick {watch.tick}; "
                     "the run goes on, its recording may be incomplete.")
        lost = sorted((watch.gone & self.needed) - {WORLD_TOKEN})
        if lost:
            role, ident = lost[0].split("/", 1)
            return (f"the {role} {ident}'s liveliness token went away at tick "
                    f"{watch.tick} (its process ended or lost its network)")
        return ""

    def _settle(self, side: Side | None, timeout: float) -> None:
        if side is not None:
            side.settle(timeout)
            return
        end = time.monotonic() + timeout
        while self.watch.stop is None and time.monotonic() < end:
            self.watch.changed.clear()
            self.watch.changed.wait(POLL_S)


def await_tokens(watch: Watch, expected: set[str], children: Children, timeout: float,
                 say: Say | None = None, outside: Collection[str] = ()) -> None:
    """Until every ``role/id`` of ``expected`` is alive; SimulationError naming the missing
    ones at ``timeout``, or at once if a child died. ``outside``: the tokens of outside
    agents, which nobody here starts: named apart ("outside agent(s) ... never joined")."""
    end = time.monotonic() + timeout
    while not expected <= watch.alive:
        dead = children.dead()
        recorder = next((c for c in dead if c.name == RECORDER), None)
        if recorder is not None and RECORDER_TOKEN in expected:
            expected.discard(RECORDER_TOKEN)  # the run goes on without a recording
            if say is not None:
                say(recorder.death_message("before the run started")
                    + " The run goes on without a recording.")
        dead = [c for c in dead if c.name != RECORDER]
        if dead:
            raise SimulationError(dead[0].death_message("before the run started"))
        left = end - time.monotonic()
        if left <= 0:
            raise SimulationError(_never_came(expected - watch.alive, set(outside), timeout,
                                              watch.run_id))
        watch.changed.clear()
        watch.changed.wait(min(left, 0.2))


def _never_came(missing: set[str], outside: set[str], timeout: float, run_id: str) -> str:
    """The start-up timeout's message: the outside agents that never joined, then the
    services of the run that never came alive (at most 20 names each)."""

    def names(tokens: list[str]) -> str:
        listed = ", ".join(m.split("/", 1)[1] for m in tokens[:20])
        return listed + (f" and {len(tokens) - 20} more" if len(tokens) > 20 else "")

    theirs, ours = sorted(missing & outside), sorted(missing - outside)
    parts = []
    if theirs:
        parts.append(f"outside agent(s) {names(theirs)} never joined within {timeout:g} s "
                     f"(run id {run_id}; what they need was printed before the wait, "
                     "docs/agents.md).")
    if ours:
        parts.append(f"{len(ours)} service(s) never came alive within {timeout:g} s: "
                     f"{names(ours)}.")
    return " ".join(parts)
