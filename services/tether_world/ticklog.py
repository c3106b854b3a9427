"""An append-only log of a run's ticks, so that a crash loses nothing already computed.

The world (or the in-process runner) appends one fixed-size record per state
and flushes it to the OS; when the run ends normally the arrays go to
trajectory.npz and metrics.npz and the log is removed. After a crash of the
world or the orchestrator, :func:`read_log` gives every complete record, and
``tether finish DIR`` (tether_world.recover) writes the run directory from it.

File: a magic line, one JSON header line (agent ids, series names), then
records of float64: tick, t, pose (N x 3), control (N x 2, the commands that
led to this state; NaN for state 0), phi (N), the metric series (S).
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


def record_size(n: int, series: int) -> int:
    return 8 * (2 + 6 * n + series)


class TickLog:
    """Writer; one :meth:`append` per state, in order."""

    def __init__(self, path: Path, agent_ids: tuple[str, ...], series: tuple[str, ...]) -> None:
        self.path = path
        self.n = len(agent_ids)
        self.series = series
        self._file: IO[bytes] | None = path.open("wb")
        header = {"agent_ids": list(agent_ids), "series": list(series)}
        self._file.write(MAGIC + json.dumps(header).encode() + b"\n")
        self._file.flush()

    def append(self, tick: int, t: float, pose: FloatArray, control: FloatArray | None,
               phi: FloatArray | None, row: dict[str, float]) -> None:
        assert self._file is not None, "the tick log is closed"
        nan = np.full(self.n, np.nan)
        record = np.concatenate([
            [float(tick), t],
            pose.reshape(-1),
            (np.full((self.n, 2), np.nan) if control is None else control).reshape(-1),
            nan if phi is None else phi,
            [row[k] for k in self.series],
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

    def trajectory(self) -> dict[str, np.ndarray]:
        """trajectory.npz's arrays."""
        return {"t": self.t, "pose": self.pose, "control": self.control, "phi": self.phi,
                "agent_ids": np.array(self.agent_ids, dtype=str)}


@dataclass(frozen=True)
class LogHeader:
    """A tick log's header: whose states, which series, and where the records start."""

    agent_ids: tuple[str, ...]
    series: tuple[str, ...]
    start: int  # byte offset of record 0

    @property
    def size(self) -> int:
        """Bytes per record."""
        return record_size(len(self.agent_ids), len(self.series))


def read_header(f: IO[bytes], path: Path) -> LogHeader:
    """The header of the log open as ``f`` (at its start); ValueError if it is none."""
    if f.read(len(MAGIC)) != MAGIC:
        raise ValueError(f"{path} is not a Tether tick log")
    try:
        header = json.loads(f.readline())
        return LogHeader(tuple(header["agent_ids"]), tuple(header["series"]), f.tell())
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"{path} has no valid tick log header") from None


def read_log(path: Path) -> TickRecords:
    """Every complete record: ids, series names, and arrays per field (a torn tail is ignored)."""
    with path.open("rb") as f:
        head = read_header(f, path)
        body = f.read()
    series = head.series
    whole = len(body) // head.size * head.size
    _, t, pose, control, phi, columns = fields(body[:whole], len(head.agent_ids), len(series))
    return TickRecords(
        agent_ids=head.agent_ids,
        t=t.copy(),
        pose=pose.copy(),
        control=control[1:].copy(),
        phi=phi[1:].copy(),
        series={name: columns[:, j].copy() for j, name in enumerate(series)},
    )


def fields(body: bytes, n: int, series: int) -> tuple[FloatArray, ...]:
    """Views of whole records' fields: tick, t (T,), pose (T, N, 3), control (T, N, 2),
    phi (T, N), series (T, S); control and phi of state 0 are NaN."""
    rec = np.frombuffer(body, dtype=np.float64).reshape(-1, record_size(n, series) // 8)
    count = len(rec)
    k = 2
    pose = rec[:, k:k + 3 * n].reshape(count, n, 3)
    k += 3 * n
    control = rec[:, k:k + 2 * n].reshape(count, n, 2)
    k += 2 * n
    phi = rec[:, k:k + n]
    k += n
    return rec[:, 0], rec[:, 1], pose, control, phi, rec[:, k:k + series]
