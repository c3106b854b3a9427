"""An append-only log of a run's ticks, so that a crash loses nothing already computed.

The world (or the in-process runner) appends one fixed-size record per state
and flushes it to the OS; when the run ends normally the arrays go to
trajectory.npz and metrics.npz and the log is removed. After a crash of the
world or the orchestrator, :func:`read_log` gives every complete record, and
``tether finish DIR`` (tether_world.recover) writes the run directory from it.

File: a magic line, one JSON header line (agent ids, series names, and the names of
the plants' own state beyond x, y, theta if any), then records of float64: tick, t,
pose (N x 3), control (N x 2, the commands that led to this state; NaN for state 0),
phi (N), the metric series (S), and the own state (N x E) if any.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from tether_core.geometry import FloatArray

MAGIC = b"TETHER-TICKLOG 1\n"
LOG_NAME = "ticks.log"


def record_size(n: int, series: int, own: int = 0) -> int:
    return 8 * (2 + 6 * n + series + own * n)


class TickLog:
    """Writer; one :meth:`append` per state, in order."""

    def __init__(self, path: Path, agent_ids: tuple[str, ...], series: tuple[str, ...],
                 own_names: tuple[str, ...] = ()) -> None:
        self.path = path
        self.n = len(agent_ids)
        self.series = series
        self.own_names = own_names
        self._file: IO[bytes] | None = path.open("wb")
        header: dict[str, list[str]] = {"agent_ids": list(agent_ids), "series": list(series)}
        if own_names:  # absent without: the log of a run of the paper's plants is as it was
            header["own_names"] = list(own_names)
        self._file.write(MAGIC + json.dumps(header).encode() + b"\n")
        self._file.flush()

    def append(self, tick: int, t: float, pose: FloatArray, control: FloatArray | None,
               phi: FloatArray | None, row: dict[str, float],
               own: FloatArray | None = None) -> None:
        """One state; ``own`` (N, E): the state beyond x, y, theta, if the log has any."""
        assert self._file is not None, "the tick log is closed"
        nan = np.full(self.n, np.nan)
        record = np.concatenate([
            [float(tick), t],
            pose.reshape(-1),
            (np.full((self.n, 2), np.nan) if control is None else control).reshape(-1),
            nan if phi is None else phi,
            [row[k] for k in self.series],
            np.zeros(0) if own is None else own.reshape(-1),
        ])
        self._file.write(record.astype(np.float64).tobytes())
        self._file.flush()  # to the OS: survives a crash of this process

    def close(self, remove: bool = False) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        if remove:
            self.path.unlink(missing_ok=True)


@dataclass(frozen=True)
class TickRecords:
    """What a tick log holds: T states and the T-1 steps between them."""

    agent_ids: tuple[str, ...]
    t: FloatArray  # (T,)
    pose: FloatArray  # (T, N, 3)
    control: FloatArray  # (T-1, N, 2)
    phi: FloatArray  # (T-1, N)
    series: dict[str, FloatArray]  # name -> (T,)
    own_names: tuple[str, ...] = ()
    own: FloatArray | None = None  # (T, N, E), if the plants have state beyond the pose

    @property
    def state(self) -> FloatArray | None:
        """(T, N, 3 + E): the whole state, if the plants have more than x, y, theta."""
        return None if self.own is None else np.concatenate([self.pose, self.own], axis=2)

    def trajectory(self) -> dict[str, np.ndarray]:
        """trajectory.npz's arrays."""
        out = {"t": self.t, "pose": self.pose, "control": self.control, "phi": self.phi,
               "agent_ids": np.array(self.agent_ids, dtype=str)}
        state = self.state
        if state is not None:
            out.update(state=state, state_names=np.array(
                ("x", "y", "theta", *self.own_names), dtype=str))
        return out


@dataclass(frozen=True)
class LogHeader:
    """A tick log's header: whose states, which series, and where the records start."""

    agent_ids: tuple[str, ...]
    series: tuple[str, ...]
    start: int  # byte offset of record 0
    own_names: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Bytes per record."""
        return record_size(len(self.agent_ids), len(self.series), len(self.own_names))


def read_header(f: IO[bytes], path: Path) -> LogHeader:
    """The header of the log open as ``f`` (at its start); ValueError if it is none."""
    if f.read(len(MAGIC)) != MAGIC:
        raise ValueError(f"{path} is not a Tether tick log")
    try:
        header = json.loads(f.readline())
        return LogHeader(tuple(header["agent_ids"]), tuple(header["series"]), f.tell(),
                         tuple(header.get("own_names", ())))
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"{path} has no valid tick log header") from None


def read_log(path: Path) -> TickRecords:
    """Every complete record: ids, series names, and arrays per field (a torn tail is ignored)."""
    with path.open("rb") as f:
        head = read_header(f, path)
        body = f.read()
    series = head.series
    whole = len(body) // head.size * head.size
    n, e = len(head.agent_ids), len(head.own_names)
    _, t, pose, control, phi, columns = fields(body[:whole], n, len(series), e)
    own = None
    if e:
        rec = np.frombuffer(body[:whole], dtype=np.float64).reshape(len(t), -1)
        own = rec[:, rec.shape[1] - n * e:].reshape(len(t), n, e).copy()
    return TickRecords(
        agent_ids=head.agent_ids,
        t=t.copy(),
        pose=pose.copy(),
        control=control[1:].copy(),
        phi=phi[1:].copy(),
        series={name: columns[:, j].copy() for j, name in enumerate(series)},
        own_names=head.own_names,
        own=own,
    )


def fields(body: bytes, n: int, series: int, own: int = 0) -> tuple[FloatArray, ...]:
    """Views of whole records' fields: tick, t (T,), pose (T, N, 3), control (T, N, 2),
    phi (T, N), series (T, S); control and phi of state 0 are NaN. ``own``: the number of
    own-state names of the log (E), whose columns come after the series."""
    rec = np.frombuffer(body, dtype=np.float64).reshape(-1, record_size(n, series, own) // 8)
    count = len(rec)
    k = 2
    pose = rec[:, k:k + 3 * n].reshape(count, n, 3)
    k += 3 * n
    control = rec[:, k:k + 2 * n].reshape(count, n, 2)
    k += 2 * n
    phi = rec[:, k:k + n]
    k += n
    return rec[:, 0], rec[:, 1], pose, control, phi, rec[:, k:k + series]
