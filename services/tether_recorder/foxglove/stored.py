"""A finished run directory as the Foxglove publisher's input, tick by tick and in any order
(the playback seeks): state k as the world published it, the neighbour-message links of
state k from messages.log, and the events of tick k. The MCAP export and the playback of
a finished run read it; the live server gets the same from the recorder.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from tether_recorder.replay import recorded_events, recorded_state
from tether_schemas.wire import EventMsg, StateMsg
from tether_world.messagelog import LOG_NAME as MESSAGES_NAME
from tether_world.messagelog import RecordedMessages, read_messages

if TYPE_CHECKING:
    from tether_world.runread import StoredRun

NO_LINKS = np.zeros((0, 2), dtype=np.intp)


class StoredTimeline:
    """States, links and events of a finished run, by tick."""

    def __init__(self, run: StoredRun) -> None:
        self.run = run
        self.ids = list(run.agent_ids)
        self.ticks = run.states
        self.columns = {k: v.tolist() for k, v in run.series.items()}
        # Links only for a run whose agents sent messages: else no such entity at all.
        self.messages: RecordedMessages | None = (
            read_messages(run.path) if (run.path / MESSAGES_NAME).exists() else None)
        self.events: dict[int, list[EventMsg]] = {}
        last = self.ticks - 1
        for event in recorded_events(run):  # an event after the last state goes with it
            self.events.setdefault(min(event.tick, last), []).append(event)

    def state(self, k: int) -> StateMsg:
        """StateMsg k, as the world published it."""
        return recorded_state(self.run, k, self.ids, self.columns)

    def links(self, k: int) -> np.ndarray | None:
        """(E, 2) agent indices, sender first: the messages delivered into the readings of
        state k; None for a run without messages."""
        if self.messages is None:
            return None
        delivered = self.messages.deliveries.get(k)
        if delivered is None:
            return NO_LINKS
        recipients, senders, _ = delivered
        return np.array([senders, recipients], dtype=np.intp).T.reshape(-1, 2)

    def events_at(self, k: int) -> list[EventMsg]:
        return self.events.get(k, [])
