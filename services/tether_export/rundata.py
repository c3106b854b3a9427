"""A finished run directory, loaded once for the exporters: the world's arrays
(trajectory.npz, metrics.npz), its events and its resolved scenario, as
tether_world.runread reads and checks them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tether_recorder.replay import recorded_events
from tether_recorder.scene import Scene
from tether_schemas.wire import EventMsg
from tether_world.rundir import SCENARIO_NAME
from tether_world.runread import StoredRun, read_run


@dataclass(frozen=True)
class RunData:
    path: Path
    run_id: str
    scenario_json: str
    scene: Scene
    agent_ids: tuple[str, ...]
    t: np.ndarray  # (T,)
    pose: np.ndarray  # (T, N, 3)
    control: np.ndarray  # (T-1, N, 2): control[k] is applied from tick k to k + 1
    phi: np.ndarray  # (T-1, N): phi_i reported with control[k]
    series: dict[str, np.ndarray]  # metrics.npz without t: name -> (T,)
    events: tuple[EventMsg, ...]
    stored: StoredRun  # what read_run checked: for the exporters that read it tick by tick
    own_names: tuple[str, ...] = ()  # the plants' state beyond x, y, theta
    own: np.ndarray | None = None  # (T, N, E), NaN where an agent's plant lacks one

    @property
    def ticks(self) -> int:
        return len(self.t)


def load_run(path: Path) -> RunData:
    """Load ``path``; a RunDirectoryError (exit 2) if it is not a finished run directory."""
    run = read_run(path)
    own_names = run.state_names[3:]
    return RunData(
        path=path, run_id=run.name,
        scenario_json=(path / SCENARIO_NAME).read_text(encoding="utf-8"),
        scene=Scene.from_scenario(run.scenario),
        agent_ids=run.agent_ids, t=run.t, pose=run.pose, control=run.control, phi=run.phi,
        series=run.series, events=tuple(recorded_events(run)), own_names=own_names,
        own=run.state[:, :, 3:] if own_names else None, stored=run)
