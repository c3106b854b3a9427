"""A recording from a finished run directory, with no bus: the same logging code and
entity layout as the live recorder, fed from trajectory.npz, metrics.npz and
events.jsonl (the world's data). In-process runs get their recording.rrd this
way, after the run, so that the reference run's timing is untouched; so does
any run made with --no-recorder (`tether recorder --from-run DIR`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tether_core.errors import ScenarioError
from tether_recorder.frames import FrameLogger
from tether_recorder.options import ViewerOptions
from tether_recorder.scene import Scene, log_scene
from tether_schemas.wire import EventMsg, StateMsg

BATCH = 100  # states per logging call


def states_of(run_dir: Path) -> Iterator[StateMsg]:
    """StateMsg k for every stored tick, as the world would have published it."""
    traj = np.load(run_dir / "trajectory.npz")
    series = np.load(run_dir / "metrics.npz")
    ids = [str(a) for a in traj["agent_ids"]]
    pose, control, phi, t = traj["pose"], traj["control"], traj["phi"], traj["t"]
    keys = [k for k in series.files if k != "t"]
    columns = {k: series[k].tolist() for k in keys}
    for k in range(len(t)):
        metrics: dict[str, float | None] = {}
        for key in keys:
            v = columns[key][k] if k < len(columns[key]) else math.nan
            metrics[key] = v if math.isfinite(v) else None
        yield StateMsg.model_construct(
            tick=k, t=float(t[k]), agent_ids=ids, pose=pose[k].tolist(),
            control=control[k - 1].tolist() if k else [],
            phi=phi[k - 1].tolist() if k else [], metrics=metrics)


def events_of(run_dir: Path) -> Iterator[EventMsg]:
    path = run_dir / "events.jsonl"
    if not path.exists():
        return
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            yield EventMsg.model_validate(json.loads(line))


def record_run_dir(run_dir: Path, rrd: Path | None = None,
                   viewer: ViewerOptions | None = None, say: Any = print) -> Path:
    """Write ``run_dir``/recording.rrd (or ``rrd``) from the run's data; returns its path."""
    from tether_recorder.service import new_recording
    from tether_recorder.viewer import open_sinks
    from tether_schemas.loading import load_scenario

    for name in ("scenario.json", "trajectory.npz", "metrics.npz"):
        if not (run_dir / name).exists():
            raise ScenarioError(f"{run_dir} is not a finished run directory: no {name}")
    scenario = load_scenario(run_dir / "scenario.json")
    scene = Scene.from_scenario(scenario)
    run_id = _run_id(run_dir, scenario.name)
    rec, blueprint = new_recording(run_id, scene)
    rrd = rrd or run_dir / "recording.rrd"
    sinks = open_sinks(rec, rrd, viewer or ViewerOptions(), run_dir / "logs")
    for line in sinks.messages:
        say(line)
    try:
        if rec.is_enabled():  # RERUN=off makes send_blueprint raise
            rec.send_blueprint(blueprint)
        log_scene(rec, scene)
        logger = FrameLogger(rec, scene)
        batch: list[StateMsg] = []
        for state in states_of(run_dir):  # in batches: one call per entity kind each
            batch.append(state)
            if len(batch) == BATCH:
                logger.log_states(batch)
                batch = []
        logger.log_states(batch)
        for event in events_of(run_dir):
            logger.log_event(event)
    finally:
        sinks.close(say)
    return rrd


def _run_id(run_dir: Path, name: str) -> str:
    """The run id from metrics.json (distributed runs have one), else the folder's name."""
    try:
        run_id = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8")).get("run_id")
    except (OSError, json.JSONDecodeError):
        run_id = None
    return str(run_id) if run_id else f"{name}-{run_dir.resolve().name}"
