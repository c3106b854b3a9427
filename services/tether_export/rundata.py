"""A finished run directory, loaded once for the exporters: the world's arrays
(trajectory.npz, metrics.npz), its events and its resolved scenario."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tether_core.errors import RunDirectoryError
from tether_recorder.replay import recorded_events, recorded_run_id
from tether_recorder.scene import Scene
from tether_schemas.wire import EventMsg

NEEDED = ("scenario.json", "trajectory.npz", "metrics.npz")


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

    @property
    def ticks(self) -> int:
        return len(self.t)


def load_run(path: Path) -> RunData:
    """Load ``path``; a RunDirectoryError (exit 2) if it is not a finished run directory."""
    from tether_schemas.loading import load_scenario

    if not path.is_dir():
        raise RunDirectoryError(f"{path} is not a directory")
    missing = [name for name in NEEDED if not (path / name).exists()]
    if missing:
        raise RunDirectoryError(f"{path} is not a finished run directory: no {', '.join(missing)}")
    scenario = load_scenario(path / "scenario.json")
    with np.load(path / "trajectory.npz") as traj:
        t, pose = traj["t"], traj["pose"]
        control, phi = traj["control"], traj["phi"]
        ids = tuple(str(a) for a in traj["agent_ids"])
    with np.load(path / "metrics.npz") as npz:
        series = {k: npz[k] for k in npz.files if k != "t"}
    return RunData(
        path=path,
        run_id=recorded_run_id(path) or f"{scenario.name}-{path.resolve().name}",
        scenario_json=(path / "scenario.json").read_text(encoding="utf-8"),
        scene=Scene.from_scenario(scenario),
        agent_ids=ids, t=t, pose=pose, control=control, phi=phi, series=series,
        events=tuple(recorded_events(path)))
