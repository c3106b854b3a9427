"""A run's neighbour messages on disk (``messages.log`` in the run directory): what each
agent sent with its commands, and which messages reached each state's readings.

Records are appended as the run goes and flushed each tick, as the tick log is, so a
crash loses nothing before it; a torn last record is not read. ``tether replay`` feeds
an agent the messages it was delivered, and the offline recording draws the links they
crossed. A run in which no agent sends a message has no such file.

Each record is one msgpack array: ``["sent", tick, senders, payloads]`` (scenario
indices and their packed messages) or ``["mail", tick, recipients, senders, sent_ticks]``
(the deliveries into the readings of state ``tick``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import msgpack
import numpy as np

from tether_bus.codec import pack
from tether_world.network import NO_MAIL, Mail

LOG_NAME = "messages.log"


class MessageLog:
    """The append side (the world's, or the in-process runner's)."""

    def __init__(self, path: Path) -> None:
        self._file: IO[bytes] = path.open("wb")

    def sent(self, tick: int, sent: dict[int, bytes]) -> None:
        senders = sorted(sent)
        self._write(["sent", tick, senders, [sent[k] for k in senders]])

    def mail(self, tick: int, mail: Mail) -> None:
        self._write(["mail", tick, mail.recipient.tolist(), mail.sender.tolist(),
                     mail.sent_tick.tolist()])

    def _write(self, record: list[object]) -> None:
        self._file.write(pack(record))
        self._file.flush()

    def close(self) -> None:
        self._file.close()


@dataclass
class RecordedMessages:
    """What a run's message log holds, by tick."""

    sent: dict[int, dict[int, bytes]] = field(default_factory=dict)
    deliveries: dict[int, tuple[list[int], list[int], list[int]]] = field(default_factory=dict)

    def mail(self, tick: int) -> Mail:
        """The deliveries into the readings of state ``tick``, with their bytes."""
        if tick not in self.deliveries:
            return NO_MAIL
        recipient, sender, sent_tick = self.deliveries[tick]
        payloads = tuple(self.sent[k][s] for k, s in zip(sent_tick, sender, strict=True))
        return Mail(np.array(recipient, dtype=np.intp), np.array(sender, dtype=np.intp),
                    payloads, np.array(sent_tick, dtype=np.intp))


def read_messages(run_dir: Path) -> RecordedMessages:
    """The run directory's message log (empty if the run sent no message)."""
    out = RecordedMessages()
    path = run_dir / LOG_NAME
    if not path.exists():
        return out
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=True)
    unpacker.feed(path.read_bytes())
    try:
        for record in unpacker:  # stops at a torn last record
            if record[0] == "sent":
                out.sent[record[1]] = dict(zip(record[2], record[3], strict=True))
            elif record[0] == "mail":
                out.deliveries[record[1]] = (record[2], record[3], record[4])
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError):
        pass  # garbage after the last good record: what a crash leaves
    return out
