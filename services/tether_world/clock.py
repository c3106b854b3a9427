"""An operator's hold on a run's clock (`tether ctl`): pause, resume, step N, rate, stop.

Requests come on zenoh's threads (the world's ``world/ctl`` queryable); the
lock-step loop asks :meth:`Clock.before_tick` before each tick, and waits there
while the run is paused. A paused run has published the state and readings of
its current tick and waits for nothing else: it advances nothing, publishes
nothing more, and no deadline runs (the wait for commands starts after the
pause). So pausing, stepping and the rate change when ticks happen, never what
they compute: the trajectory is the same bit for bit.

Each change is an event (``paused``, ``resumed``, ``stepped``, ``rate_changed``),
emitted from the loop's thread in tick order.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

Event = dict[str, Any]


class Clock:
    """Running, paused, or stepping a number of ticks; and the real-time rate."""

    def __init__(self, rate: float) -> None:
        self._cond = threading.Condition()
        self.paused = False
        self.budget = 0  # ticks still to step before pausing again (with paused set)
        self.rate = rate
        self._stopped: Callable[[], bool] = lambda: False
        self._pending: deque[Event] = deque()  # events to emit, from the loop's thread
        self._rate_changed = False

    def watch_stop(self, stopped: Callable[[], bool]) -> None:
        """A paused loop also wakes up when this says the run must stop."""
        self._stopped = stopped

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # -- requests (any thread) -----------------------------------------------------------
    def pause(self) -> str:
        with self._cond:
            if self.paused and not self.budget:
                return "already paused"
            self.paused, self.budget = True, 0
            self._cond.notify_all()
        return "pausing at the next tick"

    def resume(self) -> str:
        with self._cond:
            if not self.paused:
                return "already running"
            self.paused, self.budget = False, 0
            self._pending.append({"kind": "resumed"})
            self._cond.notify_all()
        return "resumed"

    def step(self, n: int) -> str:
        with self._cond:
            self.paused, self.budget = True, n
            self._pending.append({"kind": "stepped", "ticks": n})
            self._cond.notify_all()
        return f"stepping {n} tick{'s' if n != 1 else ''}, then pausing"

    def set_rate(self, factor: float) -> str:
        with self._cond:
            old, self.rate = self.rate, factor
            self._rate_changed = True
            self._pending.append({"kind": "rate_changed", "rate": factor, "previous": old})
            self._cond.notify_all()
        return f"rate {factor:g}" + (" (as fast as possible)" if factor == 0 else "")

    @property
    def state(self) -> str:
        with self._cond:
            return "paused" if self.paused and not self.budget else "running"

    # -- the loop's side -----------------------------------------------------------------
    def before_tick(self, emit: Callable[[Event], None]) -> bool:
        """Wait while paused; True if the rate changed since the last call (the pacer
        starts again from here). Emits the pending events."""
        announced = False
        with self._cond:
            while True:
                self._flush(emit)
                if not self.paused or self._stopped():
                    break
                if self.budget:
                    self.budget -= 1
                    break
                if not announced:
                    emit({"kind": "paused"})
                    announced = True
                self._cond.wait()
            self._flush(emit)
            changed, self._rate_changed = self._rate_changed or announced, False
        return changed

    def _flush(self, emit: Callable[[Event], None]) -> None:
        while self._pending:
            emit(self._pending.popleft())
