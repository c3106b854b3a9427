"""Neighbour messages (DESIGN.md, "Neighbour messages"): the world routes them, in both
modes alike, so that range, loss, delay and partitions are applied in one place,
seeded, and the distributed run equals the in-process run bit for bit.

A message an agent sends with its command of tick k reaches every agent within
``network.comm_radius`` of it at state k (the state its reading came from; the same
distance formula and ``<=`` as the sensor), in the readings of state k+1: one tick of
latency, as on a radio. On the way, the faults of tick k apply: a partitioned sender
or recipient loses it, a ``drop_messages`` fault of the neighbour channel loses each
link on its own with its probability (drawn from a stream of its own, in recipient
then sender order), a ``delay`` of the neighbour channel holds it ``ticks`` more
ticks. A recipient that gets no reading of that state loses its messages, and of two
messages of one sender arriving in one reading (after a delay ends) the newer is kept.

Messages travel as bytes (msgpack, packed by the sender's team); each recipient decodes
its own copy. Counts per state and totals go to the metrics: sent, delivered, and
dropped by cause (invalid, lost, partition, no_reading, superseded).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from tether_core.geometry import FloatArray
from tether_core.neighbours import NeighbourLists
from tether_core.sensing import Pairs, SensorModel
from tether_world.faults import TickFaults

_MESSAGE_STREAM = 0x3E55  # the links' loss draws, apart from the other faults' streams
# Why a message did not arrive (metrics.json's messages.dropped).
CAUSES = ("invalid", "lost", "partition", "no_reading", "superseded")


@dataclass(frozen=True)
class Mail:
    """The messages for the readings of one state: delivery m goes from ``sender[m]`` to
    ``recipient[m]`` (ascending recipient, then sender), with its packed bytes."""

    recipient: np.ndarray  # (M,) intp
    sender: np.ndarray  # (M,) intp
    payloads: tuple[bytes, ...]
    sent_tick: np.ndarray  # (M,) intp: the tick each was sent at

    def starts(self, n: int) -> np.ndarray:
        """Each of n agents' first delivery (n + 1,), for a reading batch."""
        out = np.zeros(n + 1, dtype=np.intp)
        np.cumsum(np.bincount(self.recipient, minlength=n), out=out[1:])
        return out

    def __len__(self) -> int:
        return len(self.recipient)


NO_MAIL = Mail(np.zeros(0, np.intp), np.zeros(0, np.intp), (), np.zeros(0, np.intp))


@dataclass
class _Pending:
    recipient: np.ndarray
    sender: np.ndarray
    sent_tick: int


class Router:
    """One run's neighbour messages, tick by tick (``route`` once per tick with what was
    sent, ``mail`` once per state for its readings)."""

    def __init__(self, sensor: SensorModel, comm_radius: float, seed: int) -> None:
        self.n = len(sensor.agent_ids)
        self.radius = comm_radius
        # The sensor's own pairs serve when the ranges agree; else a search of its own.
        self._finder = None if comm_radius == sensor.sensing_radius else NeighbourLists(
            SensorModel(sensor.agent_ids, sensor.workspace_radius, comm_radius,
                        np.zeros((0, 2)), sensor.informed))
        self._loss = np.random.default_rng([seed, _MESSAGE_STREAM])
        # tick -> packed message by sender index (None: no message), until no longer due
        self._sent: dict[int, np.ndarray] = {}
        self._pending: dict[int, list[_Pending]] = {}  # delivery tick -> links
        self.sent = self.delivered = 0
        self.dropped: Counter[str] = Counter()
        self._tick_counts = [0, 0, 0]  # sent, delivered, dropped: for the next state's row

    def route(self, tick: int, positions: FloatArray, sensor_pairs: Pairs,
              sent: dict[int, bytes], invalid: int, faults: TickFaults) -> None:
        """Tick ``tick``'s messages (sender -> packed) from state ``tick``'s positions;
        ``invalid``: messages the senders' controllers gave that could not be sent."""
        self._count("invalid", invalid)
        self.sent += len(sent)
        self._tick_counts = [len(sent), 0, invalid]
        if not sent:
            return
        pairs = sensor_pairs if self._finder is None else self._finder.scan(positions).pairs
        recipient, sender = pairs
        has = np.zeros(self.n, dtype=bool)
        has[list(sent)] = True
        keep = has[sender]
        recipient, sender = recipient[keep], sender[keep]
        if faults.partitioned:
            cut = np.zeros(self.n, dtype=bool)
            cut[list(faults.partitioned)] = True
            keep = ~(cut[recipient] | cut[sender])
            self._count("partition", int((~keep).sum()))
            recipient, sender = recipient[keep], sender[keep]
        for who, probability in faults.message_loss:
            at = np.flatnonzero(recipient == who) if who is not None else np.arange(
                len(recipient))
            lost = at[self._loss.random(len(at)) < probability]
            self._count("lost", len(lost))
            keep = np.ones(len(recipient), dtype=bool)
            keep[lost] = False
            recipient, sender = recipient[keep], sender[keep]
        pool = np.full(self.n, None, dtype=object)
        pool[list(sent)] = list(sent.values())
        self._sent[tick] = pool
        late = np.zeros(self.n, dtype=np.intp)
        for who, ticks in faults.message_delay.items():
            late[who] = ticks
        wait = late[recipient]
        for extra in np.unique(wait).tolist():
            on = wait == extra
            self._pending.setdefault(tick + 1 + extra, []).append(
                _Pending(recipient[on], sender[on], tick))

    def mail(self, tick: int, no_reading: set[int]) -> Mail:
        """The messages due in the readings of state ``tick`` (once per state, in order)."""
        parts = self._pending.pop(tick, [])
        if not parts:
            self._forget(tick)
            return NO_MAIL
        recipient = np.concatenate([p.recipient for p in parts])
        sender = np.concatenate([p.sender for p in parts])
        sent_at = np.concatenate([np.full(len(p.recipient), p.sent_tick, np.intp)
                                  for p in parts])
        order = np.lexsort((-sent_at, sender, recipient))  # the newest first in a tie
        recipient, sender, sent_at = recipient[order], sender[order], sent_at[order]
        newest = np.ones(len(order), dtype=bool)
        newest[1:] = (recipient[1:] != recipient[:-1]) | (sender[1:] != sender[:-1])
        self._count("superseded", int((~newest).sum()))
        reading = np.ones(len(order), dtype=bool)
        if no_reading:
            reading = ~np.isin(recipient, list(no_reading))
            self._count("no_reading", int((newest & ~reading).sum()))
        keep = newest & reading
        recipient, sender, sent_at = recipient[keep], sender[keep], sent_at[keep]
        ticks = np.unique(sent_at)
        if len(ticks) == 1:  # the usual case: every message of one tick, indexed at once
            payloads = tuple(self._sent[int(ticks[0])][sender])
        else:
            payloads = tuple(self._sent[k][s] for k, s in zip(sent_at.tolist(),
                                                              sender.tolist(), strict=True))
        self._forget(tick)
        self.delivered += len(payloads)
        self._tick_counts[1] = len(payloads)
        return Mail(recipient, sender, payloads, sent_at)

    def counts(self) -> tuple[float, float, float]:
        """Sent, delivered and dropped for the state just measured's row."""
        sent, delivered, dropped = self._tick_counts
        return float(sent), float(delivered), float(dropped)

    def totals(self) -> dict[str, object]:
        """metrics.json's ``messages``."""
        return {"sent": self.sent, "delivered": self.delivered,
                "dropped": {c: self.dropped[c] for c in CAUSES if self.dropped[c]}}

    def _count(self, cause: str, k: int) -> None:
        if k:
            self.dropped[cause] += k
            self._tick_counts[2] += k

    def _forget(self, tick: int) -> None:
        """The sent messages that no delivery still due needs."""
        needed = {p.sent_tick for due in self._pending.values() for p in due}
        for k in [k for k in self._sent if k < tick and k not in needed]:
            del self._sent[k]
