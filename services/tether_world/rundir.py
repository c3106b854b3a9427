"""The run directory of DESIGN.md: scenario.json, trajectory.npz, metrics.json,
metrics.npz (the per-tick series), events.jsonl (and recording.rrd, from the recorder).

Events are appended and flushed as they happen, and every state goes to an
append-only tick log (tether_world.ticklog) as it is computed, so a crash
leaves every tick and event up to it on disk. The arrays are written when the
run ends, however it ends; then the tick log is removed.

Reading one back is tether_world.runread's (one reader, one check, for every command).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from tether_core.errors import RunDirectoryError
from tether_core.metrics import SERIES
from tether_world.messagelog import LOG_NAME as MESSAGES_NAME
from tether_world.messagelog import MessageLog
from tether_world.ticklog import LOG_NAME, TickLog, read_log

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario
    from tether_world.network import Mail
    from tether_world.simulation import Simulation

SCENARIO_NAME, TRAJECTORY_NAME, SERIES_NAME = "scenario.json", "trajectory.npz", "metrics.npz"
METRICS_NAME, EVENTS_NAME = "metrics.json", "events.jsonl"
RUN_FILES = (SCENARIO_NAME, TRAJECTORY_NAME, METRICS_NAME, SERIES_NAME, EVENTS_NAME, LOG_NAME,
             MESSAGES_NAME)


def _jsonable(value: Any) -> Any:
    """JSON has no NaN or inf: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


class RunDirectory:
    """One run's folder. Create it with :meth:`create`; close it with :meth:`finish`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._events: IO[str] | None = None
        self._log: TickLog | None = None
        self._messages: MessageLog | None = None

    @classmethod
    def create(cls, path: Path, *, force: bool = False) -> RunDirectory:
        """Make the folder; refuse one that already holds a run unless ``force``."""
        if path.exists() and not path.is_dir():
            raise RunDirectoryError(f"--out {path} exists and is not a directory.")
        if not force and any((path / f).exists() for f in RUN_FILES):
            raise RunDirectoryError(
                f"--out {path} already holds a run; choose another folder or pass --force."
            )
        path.mkdir(parents=True, exist_ok=True)
        for name in (LOG_NAME, MESSAGES_NAME):  # a forced run's logs start afresh
            (path / name).unlink(missing_ok=True)
        run = cls(path)
        run._events = (path / EVENTS_NAME).open("w", encoding="utf-8")
        return run

    @classmethod
    def open(cls, path: Path) -> RunDirectory:
        """Reopen a folder made by :meth:`create` (by another process), appending events."""
        if not path.is_dir():
            raise RunDirectoryError(f"--out {path} is not a directory.")
        run = cls(path)
        run._events = (path / EVENTS_NAME).open("a", encoding="utf-8")
        return run

    def write_scenario(self, scenario: Scenario) -> None:
        """The resolved scenario: every default filled, every start resolved."""
        (self.path / SCENARIO_NAME).write_text(scenario.to_json(), encoding="utf-8")

    def event(self, event: dict[str, Any]) -> None:
        """Append one event line and flush it to the OS, so a crash cannot lose it.

        Each line gets ``wall``, the Unix time it was recorded, unless its sender
        stamped its own (the supervisor does, at the moment it acts): the wall-clock
        timings of faults (bench/faults.py) are read from it. The world's events on
        the bus and the run's arrays carry no wall-clock time: they stay comparable.
        """
        assert self._events is not None, "the run directory is closed"
        line = {"wall": time.time(), **event}
        self._events.write(json.dumps(_jsonable(line), sort_keys=True) + "\n")
        self._events.flush()

    def log_state(self, sim: Simulation) -> None:
        """Append the simulation's current state to the tick log (opened at the first call)."""
        if self._log is None:
            self._log = TickLog(self.path / LOG_NAME, sim.agent_ids, SERIES,
                                sim.state_names[3:])
        rows = sim.series.rows
        self._log.append(sim.tick, sim.t, sim.pose, sim.controls[-1] if sim.controls else None,
                         sim.phis[-1] if sim.phis else None, {k: rows[k][-1] for k in SERIES},
                         sim.state[:, 3:] if sim.has_own else None)

    def log_messages(self, tick: int, sent: dict[int, bytes]) -> None:
        """Append what the agents sent with their commands of ``tick`` (messages.log)."""
        self._message_log().sent(tick, sent)

    def log_mail(self, tick: int, mail: Mail) -> None:
        """Append which messages reached the readings of state ``tick``."""
        self._message_log().mail(tick, mail)

    def _message_log(self) -> MessageLog:
        if self._messages is None:
            self._messages = MessageLog(self.path / MESSAGES_NAME)
        return self._messages

    def write_arrays(
        self, trajectory: dict[str, np.ndarray], series: dict[str, np.ndarray]
    ) -> None:
        """trajectory.npz and metrics.npz, written to a temporary name and renamed (atomic)."""
        for name, arrays in ((TRAJECTORY_NAME, trajectory), (SERIES_NAME, series)):
            tmp = self.path / f".{name}.tmp"
            with tmp.open("wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]
            os.replace(tmp, self.path / name)
        if self._log is not None:  # the arrays are safe: the log has done its job
            self._log.close(remove=True)
            self._log = None

    def write_results(self, sim: Simulation, metrics: dict[str, Any]) -> None:
        """The run's arrays (trajectory.npz, metrics.npz) and metrics.json; from the tick
        log if the simulation keeps no history of its own (the same float64s)."""
        if sim.history:
            trajectory = sim.trajectory()
        else:
            assert self._log is not None, "no state was logged"
            trajectory = read_log(self.path / LOG_NAME).trajectory()
        self.write_arrays(trajectory, sim.series.arrays() | {"t": trajectory["t"]})
        self.write_metrics(metrics)

    def write_metrics(self, metrics: dict[str, Any]) -> None:
        text = json.dumps(_jsonable(metrics), indent=2, sort_keys=True)
        (self.path / METRICS_NAME).write_text(text + "\n", encoding="utf-8")

    def close(self) -> None:
        if self._events is not None:
            self._events.close()
            self._events = None
        if self._messages is not None:
            self._messages.close()
            self._messages = None
