"""A finished run directory as the Foxglove publisher's input, tick by tick and in any order
(the playback seeks): state k as the world published it (with the links of its messages,
from messages.log: tether_recorder.replay.RecordedStates) and the events of tick k. The
MCAP export and the playback of a finished run read it; the live server gets the same
from the recorder.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tether_recorder.replay import RecordedStates, recorded_events
from tether_schemas.wire import EventMsg, StateMsg

if TYPE_CHECKING:
    from tether_world.runread import StoredRun


class StoredTimeline:
    """States and events of a finished run, by tick."""

    def __init__(self, run: StoredRun) -> None:
        self.run = run
        self.ticks = run.states
        self.states = RecordedStates(run)
        self.events: dict[int, list[EventMsg]] = {}
        last = self.ticks - 1
        for event in recorded_events(run):  # an event after the last state goes with it
            self.events.setdefault(min(event.tick, last), []).append(event)

    def state(self, k: int) -> StateMsg:
        return self.states.state(k)

    def events_at(self, k: int) -> list[EventMsg]:
        return self.events.get(k, [])
