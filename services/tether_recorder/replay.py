"""A finished run directory (trajectory.npz, metrics.npz, events.jsonl: the world's data) as
the messages the world published, and the one routine that replays it into a sink: for
an offline recording (tether_recorder.offline) and for a recorder that came after the
run (tether_recorder.catchup).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from tether_recorder.sink import Sink
from tether_schemas.wire import EventMsg, StateMsg

# States per logging call: one call per entity kind for all of them costs a fraction of
# one per tick; a batch is held as Python lists, so it must not grow with the run.
REPLAY_BATCH = 100


def recorded_states(run_dir: Path) -> Iterator[StateMsg]:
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


def recorded_events(run_dir: Path) -> Iterator[EventMsg]:
    path = run_dir / "events.jsonl"
    if not path.exists():
        return
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            yield EventMsg.model_validate(json.loads(line))


def recorded_run_id(run_dir: Path) -> str | None:
    """The run id in metrics.json (distributed runs write one), or None."""
    try:
        run_id = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8")).get("run_id")
    except (OSError, json.JSONDecodeError):
        return None
    return str(run_id) if run_id else None


def replay(run_dir: Path, sink: Sink) -> None:
    """Every state, in batches of REPLAY_BATCH, then every event of ``run_dir``."""
    batch: list[StateMsg] = []
    for state in recorded_states(run_dir):
        batch.append(state)
        if len(batch) == REPLAY_BATCH:
            sink.log_states(batch)
            batch = []
    sink.log_states(batch)
    for event in recorded_events(run_dir):
        sink.log_event(event)
