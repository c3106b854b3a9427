"""The world's history queryable (``world/history``): past states and events, read from
what the world keeps on disk, for a recorder that starts late or is restarted.

Nothing is held in memory for it while the run goes: states come from the
append-only tick log (``ticks.log``, random access by tick; a torn last record
is not counted), or, in the moment between the end of the run and the world's
exit, from trajectory.npz and metrics.npz (the log is removed once those exist;
read once, by tether_world.runread, and kept); events come from events.jsonl by
byte offset (complete lines only). Answers are
chunked (CHUNK_BYTES per reply) and capped per query (PAGE_BYTES, then
``more``), so that neither side ever builds one message per run. The wire form
is tether_schemas.history.HistoryMsg.

It runs on zenoh's callback threads, never on the lock-step loop's: a chunk is a
file read and a copy of float64 bytes, no loop over agents.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeAlias

import numpy as np

from tether_bus.codec import pack
from tether_core.errors import RunDirectoryError
from tether_core.geometry import FloatArray
from tether_schemas.history import history_message
from tether_world.rundir import EVENTS_NAME
from tether_world.runread import StoredRun, read_run
from tether_world.ticklog import LOG_NAME, fields, read_header, record_size

CHUNK_BYTES = 2 * 1024 * 1024  # one reply (codec.MAX_PAYLOAD is 16 MB)
PAGE_BYTES = 8 * 1024 * 1024  # one query's answer at most


class Params(Protocol):
    """zenoh.Parameters, or a dict in tests."""

    def get(self, key: str, default: str | None = None, /) -> str | None: ...


@dataclass(frozen=True)
class Request:
    """``from=A;to=B`` (states) or ``events=OFFSET``."""

    first: int = 0
    last: int | None = None
    events: int | None = None


def parse_request(params: Params) -> Request:
    """The query's parameters; ValueError naming the bad one."""

    def number(name: str) -> int | None:
        text = params.get(name)
        if text is None or text == "":
            return None
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"history: {name}={text!r} is not an integer") from None
        if value < 0:
            raise ValueError(f"history: {name}={value} is negative")
        return value

    events = number("events")
    first, last = number("from"), number("to")
    if events is not None:
        return Request(events=events)
    return Request(first=first or 0, last=last)


@dataclass(frozen=True)
class Block:
    """Consecutive states first..first+len(t)-1, as arrays."""

    first: int
    t: FloatArray
    pose: FloatArray
    control: FloatArray
    phi: FloatArray
    metrics: dict[str, FloatArray]


# Where states come from: (latest tick, bytes per state, read(first, last) -> Block).
Source: TypeAlias = tuple[int, int, Callable[[int, int], Block]]


class History:
    """Answers history queries for one run directory."""

    def __init__(self, run_dir: Path, key: str, chunk_bytes: int = CHUNK_BYTES,
                 page_bytes: int = PAGE_BYTES) -> None:
        self.run_dir = run_dir
        self.key = key
        self.chunk_bytes = chunk_bytes
        self.page_bytes = page_bytes
        self._finished: Source | None = None

    # -- zenoh callback thread ------------------------------------------------------------
    def on_query(self, query: Any) -> None:
        with query:  # leaving it sends the final reply: the querier's get ends
            try:
                for message in self.answer(parse_request(query.parameters)):
                    query.reply(self.key, pack(message))
            except (ValueError, OSError) as exc:
                query.reply_err(str(exc).encode())

    # -- pure: what the replies are -------------------------------------------------------
    def answer(self, request: Request) -> Iterator[dict[str, Any]]:
        """The replies (wire dicts) to one request."""
        if request.events is not None:
            yield self._events(request.events)
        else:
            yield from self._states(request.first, request.last)

    def _states(self, first: int, last: int | None) -> Iterator[dict[str, Any]]:
        source = self._source()
        if source is None:
            yield history_message(latest=-1)
            return
        latest, size, read = source
        per_chunk = max(1, self.chunk_bytes // size)
        per_page = max(per_chunk, self.page_bytes // size)
        stop = latest if last is None else min(last, latest)
        capped = min(stop, first + per_page - 1)
        if first > capped:
            yield history_message(latest=latest)
            return
        for a in range(first, capped + 1, per_chunk):
            b = min(capped, a + per_chunk - 1)
            yield _block_message(read(a, b), latest, more=b == capped < stop)

    def _source(self) -> Source | None:
        """The tick log while there is one, else the finished run's arrays; None: neither."""
        try:
            return _log_source(self.run_dir / LOG_NAME)
        except FileNotFoundError:
            pass
        if self._finished is None:  # read once: the arrays of a finished run do not change
            try:
                self._finished = _finished_source(read_run(self.run_dir))
            except RunDirectoryError:
                return None
        return self._finished

    def _events(self, offset: int) -> dict[str, Any]:
        path = self.run_dir / EVENTS_NAME
        try:
            with path.open("rb") as f:
                f.seek(offset)
                data = f.read(self.chunk_bytes)
                full = len(data) == self.chunk_bytes  # there may be more after it
                cut = data.rfind(b"\n") + 1
                if cut == 0 and full:  # one line longer than a chunk: take it whole
                    data += f.readline()
                    cut = data.rfind(b"\n") + 1
                more = full and cut > 0  # a torn last line is for a later query
        except FileNotFoundError:
            return history_message(latest=self._latest())
        events = [json.loads(line) for line in data[:cut].splitlines() if line.strip()]
        return history_message(latest=self._latest(), events=events, events_next=offset + cut,
                               more=more)

    def _latest(self) -> int:
        source = self._source()
        return -1 if source is None else int(source[0])


def _log_source(path: Path) -> Source:
    """The tick log, read by random access: only whole records count (a torn tail waits)."""
    with path.open("rb") as f:
        head = read_header(f, path)
        total = f.seek(0, 2)
    n, series, size = len(head.agent_ids), head.series, head.size
    latest = (total - head.start) // size - 1

    def read(a: int, b: int) -> Block:
        with path.open("rb") as f:
            f.seek(head.start + a * size)
            body = f.read((b - a + 1) * size)
        _, t, pose, control, phi, columns = fields(body, n, len(series), len(head.own_names))
        return Block(a, t, pose, control, phi,
                     {name: columns[:, j] for j, name in enumerate(series)})

    return latest, size, read


def _finished_source(run: StoredRun) -> Source:
    """A finished run's arrays (the moment between write_results and the world's exit)."""
    t, pose, metrics = run.t, run.pose, run.series
    n = len(run.agent_ids)
    control = np.concatenate([np.full((1, n, 2), np.nan), run.control])
    phi = np.concatenate([np.full((1, n), np.nan), run.phi])

    def read(a: int, b: int) -> Block:
        return Block(a, t[a:b + 1], pose[a:b + 1], control[a:b + 1], phi[a:b + 1],
                     {k: v[a:b + 1] for k, v in metrics.items()})

    return len(t) - 1, record_size(n, len(metrics)), read  # the bytes of what is sent


def _block_message(block: Block, latest: int, more: bool) -> dict[str, Any]:
    def raw(array: FloatArray) -> bytes:
        return np.ascontiguousarray(array, dtype="<f8").tobytes()

    return history_message(
        latest=latest, more=more, first=block.first, count=len(block.t),
        agents=block.pose.shape[1], t=block.t.tolist(), pose=raw(block.pose),
        control=raw(block.control), phi=raw(block.phi),
        metrics={k: [x if math.isfinite(x) else None for x in v.tolist()]
                 for k, v in block.metrics.items()})
