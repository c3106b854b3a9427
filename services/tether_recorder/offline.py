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

from tether_recorder.frames import FrameLogger
from tether_recorder.options import ViewerOptions
from tether_recorder.replay import replay
from tether_recorder.scene import Scene, log_scene
from tether_world.runread import read_run


def record_run_dir(run_dir: Path, rrd: Path | None = None,
                   viewer: ViewerOptions | None = None, say: Any = print) -> Path:
    """Write ``run_dir``/recording.rrd (or ``rrd``) from the run's data; returns its path.
    RunDirectoryError (exit 2) if ``run_dir`` is not a finished run directory."""
    from tether_recorder.service import new_recording
    from tether_recorder.viewer import open_sinks

    run = read_run(run_dir)
    scene = Scene.from_scenario(run.scenario)
    # Distributed runs name theirs in metrics.json; else the folder's name stands for it.
    rec, blueprint = new_recording(run.name, scene)
    rrd = rrd or run_dir / "recording.rrd"
    sinks = open_sinks(rec, rrd, viewer or ViewerOptions(), run_dir / "logs")
    for line in sinks.messages:
        say(line)
    try:
        if rec.is_enabled():  # RERUN=off makes send_blueprint raise
            rec.send_blueprint(blueprint)
        log_scene(rec, scene)
        replay(run, FrameLogger(rec, scene))
    finally:
        sinks.close(say)
    return rrd
