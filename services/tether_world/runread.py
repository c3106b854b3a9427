"""Reading a run directory (what tether_world.rundir writes), for every command that
reads one: `tether export`, `plot`, `field --run`, `replay`, `recorder --from-run`, a
recorder that came after the run, and the world's own history.

:func:`read_run` checks the directory once and cheaply: its files, the agents of
trajectory.npz against scenario.json's, and the arrays' shapes (from the .npy headers,
without reading the arrays); anything wrong is a RunDirectoryError (exit 2) naming the
directory and what is missing or wrong. The arrays are read at their first use, once.

A finished run has trajectory.npz and metrics.npz. A run still going, or one whose
world crashed, has only its tick log (ticks.log): ``tick_log=True`` reads its states
from there instead (`tether replay`); everyone else needs a finished run.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from tether_core.errors import RunDirectoryError, ScenarioError
from tether_core.geometry import FloatArray
from tether_world.rundir import (
    EVENTS_NAME,
    METRICS_NAME,
    SCENARIO_NAME,
    SERIES_NAME,
    TRAJECTORY_NAME,
)
from tether_world.ticklog import LOG_NAME, TickRecords, read_log

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

STATE_ARRAYS = ("t", "pose", "control", "phi")
T = TypeVar("T")


@dataclass(frozen=True)
class StoredRun:
    """A run directory that :func:`read_run` has checked: its scenario, agents and number of
    states now; its arrays, series, events and metrics.json at their first use."""

    path: Path
    scenario: Scenario
    states: int  # T: the states of ticks 0 .. T-1
    log: TickRecords | None = None  # the states, if they come from the tick log

    @property
    def agent_ids(self) -> tuple[str, ...]:
        """The scenario's, which are the arrays' (checked)."""
        return self.scenario.agent_ids

    @property
    def finished(self) -> bool:
        """Whether the states come from trajectory.npz and metrics.npz (not the tick log)."""
        return self.log is None

    @property
    def t(self) -> FloatArray:  # (T,)
        return self._states["t"]

    @property
    def pose(self) -> FloatArray:  # (T, N, 3)
        return self._states["pose"]

    @property
    def control(self) -> FloatArray:  # (T-1, N, 2): control[k] is applied from tick k to k+1
        return self._states["control"]

    @property
    def phi(self) -> FloatArray:  # (T-1, N): phi_i reported with control[k]
        return self._states["phi"]

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """The columns of :attr:`state`: x, y, theta and the plants' own state."""
        return self.scenario.state_names

    @cached_property
    def state(self) -> FloatArray:
        """(T, N, S): the whole state, the pose and, for plants with more than x, y, theta,
        their own state (trajectory.npz's ``state``); the pose itself for the others."""
        if len(self.state_names) == 3:
            return self.pose
        if self.log is not None:
            assert self.log.state is not None
            return self.log.state
        state: FloatArray = _load(self.path / TRAJECTORY_NAME, ("state",))["state"]
        return state

    @cached_property
    def _states(self) -> dict[str, FloatArray]:
        if self.log is not None:
            return {k: getattr(self.log, k) for k in STATE_ARRAYS}
        return _load(self.path / TRAJECTORY_NAME, STATE_ARRAYS)

    @cached_property
    def series(self) -> dict[str, FloatArray]:
        """The per-tick metrics, name -> (T,) (metrics.npz without its ``t``)."""
        if self.log is not None:
            return dict(self.log.series)
        path = self.path / SERIES_NAME
        with np.load(path) as npz:
            names = tuple(k for k in npz.files if k != "t")
        return _load(path, names)

    def events(self) -> Iterator[dict[str, Any]]:
        """events.jsonl, in order (see :func:`read_events`)."""
        return read_events(self.path)

    @cached_property
    def metrics(self) -> dict[str, Any]:
        """metrics.json ({} if there is none or it cannot be read: a crashed run's)."""
        try:
            metrics = json.loads((self.path / METRICS_NAME).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        return metrics if isinstance(metrics, dict) else {}

    @property
    def run_id(self) -> str | None:
        """The run id in metrics.json (distributed runs write one), or None."""
        run_id = self.metrics.get("run_id")
        return str(run_id) if run_id else None

    @property
    def name(self) -> str:
        """The run id, or else the scenario's and the folder's names (for a recording)."""
        return self.run_id or f"{self.scenario.name}-{self.path.resolve().name}"


def read_events(run_dir: Path) -> Iterator[dict[str, Any]]:
    """The events of events.jsonl, in order; none if it is missing. A line that is not a
    JSON object (the torn last line of a crash) is left out."""
    try:
        f = (run_dir / EVENTS_NAME).open(encoding="utf-8")
    except FileNotFoundError:
        return
    with f:
        for line in f:
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if isinstance(event, dict):
                yield event


def read_run(path: Path, *, tick_log: bool = False) -> StoredRun:
    """The run directory ``path``, checked (see the module's doc); ``tick_log``: a run with
    only its tick log (still going, or crashed) is accepted, its states read from it."""
    if not path.exists():
        raise RunDirectoryError(f"{path}: no such run directory.")
    if not path.is_dir():
        raise RunDirectoryError(f"{path} is not a directory, so not a run directory.")
    finished = all((path / n).is_file() for n in (TRAJECTORY_NAME, SERIES_NAME))
    from_log = tick_log and not finished and (path / LOG_NAME).is_file()
    wanted = (SCENARIO_NAME,) if from_log else (SCENARIO_NAME, TRAJECTORY_NAME, SERIES_NAME)
    missing = [n for n in wanted if not (path / n).is_file()]
    if missing:
        raise RunDirectoryError(_missing(path, missing, tick_log))
    scenario = _scenario(path)
    if from_log:
        log = _read(path / LOG_NAME, read_log)
        _same_agents(path / LOG_NAME, log.agent_ids, scenario)
        if ("x", "y", "theta", *log.own_names) != scenario.state_names:
            raise RunDirectoryError(f"{path}: {LOG_NAME} holds the state {log.own_names} "
                                    f"beyond the pose, and the scenario's plants "
                                    f"{scenario.state_names[3:]}: not the same run.")
        return StoredRun(path, scenario, len(log.t), log)
    return StoredRun(path, scenario, _check_arrays(path, scenario))


def _same_agents(source: Path, ids: tuple[str, ...], scenario: Scenario) -> None:
    if ids != scenario.agent_ids:
        raise RunDirectoryError(f"{source.parent}: {source.name} and {SCENARIO_NAME} name "
                                "other agents: the two files are not of the same run.")


def _missing(path: Path, missing: list[str], tick_log: bool) -> str:
    if tick_log:
        parts = [f"no {SCENARIO_NAME}"] if SCENARIO_NAME in missing else []
        if len(missing) > len(parts):
            parts.append(f"no states (neither {TRAJECTORY_NAME} and {SERIES_NAME} nor "
                         f"{LOG_NAME})")
        return f"{path} is not a run directory: {'; '.join(parts)}."
    text = f"{path} is not a finished run directory: no {', '.join(missing)}"
    if (path / LOG_NAME).is_file():
        return (f"{text}; its {LOG_NAME} holds a run still going or crashed (`tether finish "
                f"{path}` finishes a crashed one).")
    return text + "."


def _scenario(path: Path) -> Scenario:
    from tether_schemas.loading import load_scenario

    try:
        return load_scenario(path / SCENARIO_NAME)
    except ScenarioError as exc:  # the same sentences, as what it is here: a bad directory
        raise RunDirectoryError(exc.problems, exc.source) from None


def _check_arrays(path: Path, scenario: Scenario) -> int:
    """The number of states of trajectory.npz, after checking its agents and the shapes of
    its arrays and of metrics.npz's series (from their headers)."""
    traj = _read(path / TRAJECTORY_NAME, _shapes)
    absent = [k for k in (*STATE_ARRAYS, "agent_ids") if k not in traj]
    if absent:
        raise RunDirectoryError(f"{path}: {TRAJECTORY_NAME} has no {', '.join(absent)} "
                                "array(s).")
    ids = _load(path / TRAJECTORY_NAME, ("agent_ids",))["agent_ids"]
    _same_agents(path / TRAJECTORY_NAME, tuple(str(a) for a in ids), scenario)
    n = len(scenario.agent_ids)
    states = traj["t"][0] if len(traj["t"]) == 1 else -1
    if states < 1 or traj["pose"] != (states, n, 3) or traj["control"] != (states - 1, n, 2) \
            or traj["phi"] != (states - 1, n):
        raise RunDirectoryError(
            f"{path}: {TRAJECTORY_NAME}'s arrays do not have the shapes of a run of {n} agents "
            f"(t {traj['t']}, pose {traj['pose']}, control {traj['control']}, phi "
            f"{traj['phi']}; want (T,), (T, {n}, 3), (T-1, {n}, 2), (T-1, {n}) with T >= 1).")
    names = scenario.state_names
    if len(names) > 3 and traj.get("state") != (states, n, len(names)):
        raise RunDirectoryError(
            f"{path}: {TRAJECTORY_NAME} has no state array of shape (T, {n}, {len(names)}) "
            f"(got {traj.get('state')}), though the scenario's plants have the state "
            f"{', '.join(names)}.")
    series = _read(path / SERIES_NAME, _shapes)
    wrong = sorted(k for k, shape in series.items() if shape != (states,))
    if wrong:
        raise RunDirectoryError(f"{path}: {SERIES_NAME} does not hold one value per state "
                                f"({states}) in {', '.join(wrong)}.")
    return states


def _shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """The shape of every array of an .npz, from its .npy headers (no data read)."""
    shapes = {}
    with zipfile.ZipFile(path) as archive:
        for member in archive.namelist():
            if not member.endswith(".npy"):
                continue
            with archive.open(member) as f:
                version = np.lib.format.read_magic(f)
                read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                        else np.lib.format.read_array_header_2_0)
                shapes[member[: -len(".npy")]] = tuple(read(f)[0])
    return shapes


def _load(path: Path, names: tuple[str, ...]) -> dict[str, Any]:
    """Arrays ``names`` of an .npz (checked by :func:`read_run`, but it may be torn)."""

    def load(p: Path) -> dict[str, Any]:
        with np.load(p) as npz:
            return {k: npz[k] for k in names}

    return _read(path, load)


def _read(path: Path, read: Callable[[Path], T]) -> T:
    """``read(path)``, with what can go wrong reading a file as a RunDirectoryError."""
    try:
        return read(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise RunDirectoryError(f"{path} cannot be read: {exc}.") from None
