"""The observation of one agent: a fixed-size float64 vector made from its own reading
and nothing else, one code for the environment (many agents at once) and for the
``policy`` controller (one agent, or a host's batch).

Row layout (``Observation.names()`` lists it), lengths in units of the sensing radius
R_s and clipped to ``[-clip, clip]``:

* the ``neighbors`` nearest sensed neighbours, nearest first (ties in the scenario's
  agent order), each ``x, y`` (p_j - p_i), ``cos, sin`` of its relative heading, and
  ``present`` (1; a missing neighbour's slot is all zeros); with ``messages: m > 0``
  also the first m numbers of the message it sent last tick and ``heard`` (1 if it sent
  a list of m or fewer finite numbers; shorter lists are padded with zeros);
* the ``obstacles`` nearest obstacles in range, each ``x, y, present``;
* the vector to the nearest point of the workspace boundary, ``x, y``;
* the agent's own heading, ``cos, sin``;
* its own position ``x, y`` and ``informed`` (1): informed agents only, zeros otherwise;
* with ``own: [vx, vy, ...]``, those entries of its ``reading.own`` (its plant's state
  beyond x, y, theta: a double integrator's velocity), in the plant's units, clipped to
  ``[-clip, clip]``; 0 where its plant has no such state.

With ``frame: body`` every vector (neighbours, obstacles, boundary, position) is turned
into the agent's own axes (x ahead, y to the left), which suits unicycles.

Why the same bits everywhere: every step is an elementwise NumPy operation or a stable
sort of one agent's own entries, so row r of a batch is the same float64s as agent r
encoded alone (tests/test_learn_observation.py checks it); the controller and the
environment run this module's :func:`encode_rows` and nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tether_agent.api import Reading
from tether_bus.codec import unpack_message
from tether_core.reading import BatchReading

MAX_SLOTS = 64
MAX_MESSAGE_FLOATS = 64


class Observation(BaseModel):
    """How a reading becomes a vector (the module's docstring has the layout)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    neighbors: int = Field(default=6, ge=0, le=MAX_SLOTS,
                           description="Nearest sensed neighbours encoded (k); padded with "
                           "zeros and a 0 'present' flag when fewer are sensed.")
    obstacles: int = Field(default=2, ge=0, le=MAX_SLOTS,
                           description="Nearest obstacles in range encoded.")
    frame: Literal["world", "body"] = Field(
        default="world", description="world: vectors in the world's axes; body: in the "
        "agent's own (x ahead, y to the left), turned by its compass heading.")
    messages: int = Field(default=0, ge=0, le=MAX_MESSAGE_FLOATS,
                          description="Numbers of each encoded neighbour's last message "
                          "(a list of numbers) put in its slot, with a 'heard' flag; 0: none.")
    own: tuple[str, ...] = Field(
        default=(), max_length=MAX_SLOTS, strict=False,  # a saved policy's list reads back
        description="Names of the agent's own plant state (reading.own: vx, vy, ...) put "
        "at the end of the row, in the plant's units; 0 where its plant has no such state.")
    clip: float = Field(default=10.0, gt=0, le=1e6,
                        description="Lengths (in sensing radii) and message numbers are "
                        "clipped to [-clip, clip].")

    # -- the layout ------------------------------------------------------------------

    @property
    def slot(self) -> int:
        """Width of one neighbour's slot."""
        return 5 + (self.messages + 1 if self.messages else 0)

    @property
    def size(self) -> int:
        return self.neighbors * self.slot + 3 * self.obstacles + 2 + 2 + 3 + len(self.own)

    def names(self) -> list[str]:
        """The name of every entry of a row, in order."""
        out = []
        for j in range(self.neighbors):
            out += [f"neighbor{j}.{f}" for f in ("x", "y", "cos", "sin", "present")]
            if self.messages:
                out += [f"neighbor{j}.message{m}" for m in range(self.messages)]
                out.append(f"neighbor{j}.heard")
        for j in range(self.obstacles):
            out += [f"obstacle{j}.{f}" for f in ("x", "y", "present")]
        return [*out, "boundary.x", "boundary.y", "heading.cos", "heading.sin",
                "position.x", "position.y", "informed", *(f"own.{n}" for n in self.own)]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Each entry's low and high: ±clip for lengths and message numbers, ±1 for
        cosines and sines, [0, 1] for flags."""
        names = self.names()
        high = np.array([1.0 if n.endswith((".cos", ".sin", ".present", ".heard", "informed"))
                         else self.clip for n in names])
        low = np.where([n.endswith((".present", ".heard", "informed")) for n in names],
                       0.0, -high)
        return low, high

    # -- encoding --------------------------------------------------------------------

    def encode(self, reading: Reading, sensing_radius: float) -> np.ndarray:
        """One agent's row, (1, size)."""
        return self.encode_rows(rows_of_reading(reading, self.messages > 0, self.own),
                                sensing_radius)

    def encode_batch(self, batch: BatchReading, sensing_radius: float) -> np.ndarray:
        """The rows of a batch of readings, (n, size)."""
        return self.encode_rows(rows_of_batch(batch, self.messages > 0, self.own),
                                sensing_radius)

    def encode_rows(self, rows: Rows, sensing_radius: float) -> np.ndarray:
        n = len(rows.heading)
        out = np.zeros((n, self.size))
        c, s = np.cos(rows.heading), np.sin(rows.heading)
        r_s, lim = float(sensing_radius), self.clip
        k, m = self.neighbors, self.obstacles
        if k:
            entry, ok = nearest(rows.starts, rows.neighbor_rel, k)
            block = np.zeros((n, k, self.slot))
            if ok.any():
                x, y = self._turned(rows.neighbor_rel[entry], c[:, None], s[:, None])
                heading = rows.neighbor_heading[entry]
                block[..., 0] = np.where(ok, np.clip(x / r_s, -lim, lim), 0.0)
                block[..., 1] = np.where(ok, np.clip(y / r_s, -lim, lim), 0.0)
                block[..., 2] = np.where(ok, np.cos(heading), 0.0)
                block[..., 3] = np.where(ok, np.sin(heading), 0.0)
                block[..., 4] = ok
                if self.messages and rows.neighbor_messages is not None:
                    self._put_messages(block, rows.neighbor_messages, entry, ok)
            out[:, : k * self.slot] = block.reshape(n, -1)
        base = k * self.slot
        if m:
            entry, ok = nearest(rows.obstacle_starts, rows.obstacle_rel, m)
            block = np.zeros((n, m, 3))
            if ok.any():
                x, y = self._turned(rows.obstacle_rel[entry], c[:, None], s[:, None])
                block[..., 0] = np.where(ok, np.clip(x / r_s, -lim, lim), 0.0)
                block[..., 1] = np.where(ok, np.clip(y / r_s, -lim, lim), 0.0)
                block[..., 2] = ok
            out[:, base : base + 3 * m] = block.reshape(n, -1)
            base += 3 * m
        x, y = self._turned(rows.boundary, c, s)
        out[:, base] = np.clip(x / r_s, -lim, lim)
        out[:, base + 1] = np.clip(y / r_s, -lim, lim)
        out[:, base + 2] = c
        out[:, base + 3] = s
        known = np.flatnonzero(rows.informed)
        if len(known):
            x, y = self._turned(rows.position[known], c[known], s[known])
            out[known, base + 4] = np.clip(x / r_s, -lim, lim)
            out[known, base + 5] = np.clip(y / r_s, -lim, lim)
            out[known, base + 6] = 1.0
        if rows.own is not None:
            out[:, base + 7 :] = np.clip(rows.own, -lim, lim)
        return out

    def _turned(self, v: np.ndarray, c: np.ndarray,
                s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectors (..., 2) in the frame asked for; ``c, s``: cos and sin of each one's
        agent's heading (broadcast against them)."""
        x, y = v[..., 0], v[..., 1]
        if self.frame == "world":
            return x, y
        return c * x + s * y, c * y - s * x

    def _put_messages(self, block: np.ndarray, messages: Sequence[Any], entry: np.ndarray,
                      ok: np.ndarray) -> None:
        m, lim = self.messages, self.clip
        for row, j in zip(*np.nonzero(ok), strict=True):
            numbers = message_numbers(messages[int(entry[row, j])], m)
            if numbers is not None:
                block[row, j, 5 : 5 + m] = np.clip(numbers, -lim, lim)
                block[row, j, 5 + m] = 1.0


def message_numbers(value: Any, m: int) -> list[float] | None:
    """A neighbour's message as m floats (padded with zeros), or None if it is not a list
    of at most m finite numbers."""
    if not isinstance(value, list | tuple) or len(value) > m:
        return None
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return None
    numbers = [float(v) for v in value]
    if not all(math.isfinite(v) for v in numbers):
        return None
    return numbers + [0.0] * (m - len(numbers))


def nearest(starts: np.ndarray, rel: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest entries of each of n rows, nearest first, ties in entry order: (n, k)
    entry indices (0 where there is none) and whether there is one. Each row's squared
    distances are sorted on their own (a stable sort of one row of a padded matrix), so a
    row sorts the same alone and in any batch."""
    counts = np.diff(starts)
    n = len(counts)
    ok = np.arange(k)[None, :] < counts[:, None]
    if not len(rel):
        return np.zeros((n, k), dtype=np.intp), ok
    row = np.repeat(np.arange(n), counts)
    d2 = np.full((n, int(counts.max())), np.inf)
    d2[row, np.arange(len(row)) - starts[row]] = rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1]
    order = np.argsort(d2, axis=1, kind="stable")[:, :k]
    entry = np.zeros((n, k), dtype=np.intp)
    entry[:, : order.shape[1]] = starts[:-1, None] + order
    entry[~ok] = 0
    return entry, ok


@dataclass(frozen=True)
class Rows:
    """What the encoder reads of n agents' readings: tether_core.reading.BatchReading's
    arrays, and the message of each neighbour entry's sender (None: none)."""

    starts: np.ndarray
    neighbor_rel: np.ndarray
    neighbor_heading: np.ndarray
    obstacle_starts: np.ndarray
    obstacle_rel: np.ndarray
    boundary: np.ndarray
    heading: np.ndarray
    informed: np.ndarray
    position: np.ndarray
    neighbor_messages: Sequence[Any] | None = None
    own: np.ndarray | None = None  # (n, len(names asked)): 0 where a plant has none


def rows_of_batch(batch: BatchReading, messages: bool = False,
                  own: Sequence[str] = ()) -> Rows:
    return Rows(batch.starts, batch.neighbor_rel.reshape(-1, 2), batch.neighbor_heading,
                batch.obstacle_starts, batch.obstacle_rel.reshape(-1, 2),
                batch.boundary.reshape(-1, 2), batch.heading, batch.informed,
                batch.position.reshape(-1, 2), _batch_messages(batch) if messages else None,
                _batch_own(batch, own) if own else None)


def _batch_own(batch: BatchReading, names: Sequence[str]) -> np.ndarray:
    out = np.zeros((batch.n, len(names)))
    if batch.own is None:
        return out
    column = {name: j for j, name in enumerate(batch.own_names)}
    for k, name in enumerate(names):
        if name in column:
            values = batch.own[:, column[name]]
            out[:, k] = np.where(np.isnan(values), 0.0, values)
    return out


def rows_of_reading(reading: Reading, messages: bool = False,
                    own: Sequence[str] = ()) -> Rows:
    k, m = len(reading.neighbor_ids), len(reading.obstacle_rel)
    position = reading.position
    heard = None
    if messages:
        got: Mapping[str, Any] = reading.messages
        heard = [got.get(j) for j in reading.neighbor_ids]
    return Rows(
        starts=np.array([0, k], dtype=np.intp),
        neighbor_rel=np.asarray(reading.neighbor_rel, dtype=np.float64).reshape(-1, 2),
        neighbor_heading=np.asarray(reading.neighbor_heading, dtype=np.float64).reshape(-1),
        obstacle_starts=np.array([0, m], dtype=np.intp),
        obstacle_rel=np.asarray(reading.obstacle_rel, dtype=np.float64).reshape(-1, 2),
        boundary=np.asarray(reading.boundary, dtype=np.float64).reshape(1, 2),
        heading=np.array([reading.heading], dtype=np.float64),
        informed=np.array([position is not None]),
        position=(np.zeros((1, 2)) if position is None
                  else np.asarray(position, dtype=np.float64).reshape(1, 2)),
        neighbor_messages=heard,
        own=np.array([[float(reading.own.get(name, 0.0)) for name in own]]) if own else None)


def _batch_messages(batch: BatchReading) -> list[Any] | None:
    """Each neighbour entry's message from its sender in this reading (None: none)."""
    if batch.message_starts is None or batch.message_sender is None:
        return None
    out: list[Any] = [None] * len(batch.neighbor)
    ms, senders = batch.message_starts.tolist(), batch.message_sender.tolist()
    starts, neighbor = batch.starts.tolist(), batch.neighbor.tolist()
    for r in range(batch.n):
        if ms[r + 1] == ms[r]:
            continue
        heard = {senders[x]: unpack_message(batch.message_payloads[x])
                 for x in range(ms[r], ms[r + 1])}
        for entry in range(starts[r], starts[r + 1]):
            out[entry] = heard.get(neighbor[entry])
    return out
