"""A recording from a finished run directory, with no bus: the same logging code and
entity layout as the live recorder, fed from trajectory.npz, metrics.npz and
events.jsonl (the world's data) by tether_recorder.replay. In-process runs get
their recording.rrd this way, after the run, so that the reference run's timing
is untouched; so does any run made with --no-recorder (`tether recorder
--from-run DIR`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tether_core.errors import RunDirectoryError
from tether_recorder.frames import FrameLogger
from tether_recorder.options import ViewerOptions
from tether_recorder.replay import recorded_run_id, replay
from tether_recorder.scene import Scene, log_scene


def record_run_dir(run_dir: Path, rrd: Path | None = None,
                   viewer: ViewerOptions | None = None, say: Any = print) -> Path:
    """Write ``run_dir``/recording.rrd (or ``rrd``) from the run's data; returns its path."""
    from tether_recorder.service import new_recording
    from tether_recorder.viewer import open_sinks
    from tether_schemas.loading import load_scenario

    for name in ("scenario.json", "trajectory.npz", "metrics.npz"):
        if not (run_dir / name).exists():
            raise RunDirectoryError(f"{run_dir} is not a finished run directory: no {name}")
    scenario = load_scenario(run_dir / "scenario.json")
    scene = Scene.from_scenario(scenario)
    # Distributed runs name theirs in metrics.json; else the folder's name stands for it.
    run_id = recorded_run_id(run_dir) or f"{scenario.name}-{run_dir.resolve().name}"
    rec, blueprint = new_recording(run_id, scene)
    rrd = rrd or run_dir / "recording.rrd"
    sinks = open_sinks(rec, rrd, viewer or ViewerOptions(), run_dir / "logs")
    for line in sinks.messages:
        say(line)
    try:
        if rec.is_enabled():  # RERUN=off makes send_blueprint raise
            rec.send_blueprint(blueprint)
        log_scene(rec, scene)
        replay(run_dir, FrameLogger(rec, scene))
    finally:
        sinks.close(say)
    return rrd
