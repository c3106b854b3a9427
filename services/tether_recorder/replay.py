"""A finished run directory (trajectory.npz, metrics.npz, events.jsonl: the world's data,
read by tether_world.runread) as the messages the world published, and the one routine
that replays it into a sink: for an offline recording (tether_recorder.offline) and for
a recorder that came after the run (tether_recorder.catchup).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

from tether_recorder.sink import Sink
from tether_schemas.wire import EventMsg, StateMsg

if TYPE_CHECKING:
    from tether_world.runread import StoredRun

# States per logging call: one call per entity kind for all of them costs a fraction of
# one per tick; a batch is held as Python lists, so it must not grow with the run.
REPLAY_BATCH = 100


def recorded_states(run: StoredRun) -> Iterator[StateMsg]:
    """StateMsg k for every stored tick, as the world would have published it (with the
    links of its messages, from messages.log)."""
    at = RecordedStates(run)
    for k in range(run.states):
        yield at.state(k)


class RecordedStates:
    """StateMsg k of a finished run, in any order (the Foxglove playback seeks)."""

    def __init__(self, run: StoredRun) -> None:
        from tether_world.messagelog import read_messages

        self.run = run
        self.ids = list(run.agent_ids)
        self.columns = {k: v.tolist() for k, v in run.series.items()}
        self.delivered = read_messages(run.path).deliveries
        self.own_names = list(run.state_names[3:])
        self.own = run.state[:, :, 3:] if self.own_names else None

    def state(self, k: int) -> StateMsg:
        run = self.run
        metrics = {key: v if math.isfinite(v := column[k]) else None
                   for key, column in self.columns.items()}
        recipient, sender, _ = self.delivered.get(k, ([], [], []))
        return StateMsg.model_construct(
            tick=k, t=float(run.t[k]), agent_ids=self.ids, pose=run.pose[k].tolist(),
            control=run.control[k - 1].tolist() if k else [],
            phi=run.phi[k - 1].tolist() if k else [], metrics=metrics,
            links=list(zip(sender, recipient, strict=True)),
            own_names=self.own_names if self.own is not None else [],
            own=self.own[k].tolist() if self.own is not None else [])


def recorded_events(run: StoredRun) -> Iterator[EventMsg]:
    for event in run.events():
        yield EventMsg.model_validate(event)


def replay(run: StoredRun, sink: Sink) -> None:
    """Every state, in batches of REPLAY_BATCH, then every event of ``run``."""
    batch: list[StateMsg] = []
    for state in recorded_states(run):
        batch.append(state)
        if len(batch) == REPLAY_BATCH:
            sink.log_states(batch)
            batch = []
    sink.log_states(batch)
    for event in recorded_events(run):
        sink.log_event(event)
