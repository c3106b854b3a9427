"""Parquet: the trajectory in long form, one row per tick and agent, and the per-tick
metrics in a second file.

``FILE`` (default ``DIR/trajectory.parquet``) has the columns ``tick`` (int64), ``t``,
``agent`` (string), ``x``, ``y``, ``theta``, ``control_0``, ``control_1``, ``phi``
(float64). Row (k, i) holds pose k of agent i and the command agent i computed from
reading k, applied from tick k to k + 1 (control[k] and phi[k] of trajectory.npz), so
the last tick's control and phi are null; a NaN phi is a missed command, as in
trajectory.npz. Plants with state beyond x, y, theta add a float64 column per state
name (``vx``, ``vy``; ``state_NAME`` if the name is taken), NaN for agents whose plant
has no such state. The metrics go to ``STEM.metrics.parquet`` beside it (default
``DIR/trajectory.metrics.parquet``): ``tick``, ``t`` and one float64 column per
series of metrics.npz. Every value is the run directory's float64, bit for bit.
The resolved scenario is in both files' schema metadata (key ``tether.scenario``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tether_export.rundata import RunData


def metrics_path(out: Path) -> Path:
    """Where the metrics file of trajectory file ``out`` goes: STEM.metrics.parquet."""
    return out.with_name(f"{out.stem}.metrics.parquet")


def trajectory_table(run: RunData) -> Any:
    import pyarrow as pa  # type: ignore[import-untyped]

    steps, n = run.pose.shape[0], run.pose.shape[1]
    moved = run.control.shape[0]  # T - 1: the last tick has no command
    flat = moved * n
    valid = np.zeros(steps * n, dtype=bool)
    valid[:flat] = True
    mask = ~valid

    def padded(values: np.ndarray) -> Any:
        full = np.zeros(steps * n, dtype=np.float64)
        full[:flat] = values.reshape(-1)
        return pa.array(full, type=pa.float64(), mask=mask)

    pose = run.pose.reshape(-1, 3)
    control = run.control.reshape(-1, 2)
    columns = {
        "tick": pa.array(np.repeat(np.arange(steps, dtype=np.int64), n)),
        "t": pa.array(np.repeat(run.t, n)),
        "agent": pa.array(np.tile(np.array(run.agent_ids, dtype=object), steps),
                          type=pa.string()),
        "x": pa.array(pose[:, 0]),
        "y": pa.array(pose[:, 1]),
        "theta": pa.array(pose[:, 2]),
        "control_0": padded(control[:, 0]),
        "control_1": padded(control[:, 1]),
        "phi": padded(run.phi),
    }
    if run.own is not None:  # the plants' own state (vx, vy, ...), NaN where a plant lacks it
        own = run.own.reshape(-1, len(run.own_names))
        for j, name in enumerate(run.own_names):
            columns[name if name not in columns else f"state_{name}"] = pa.array(own[:, j])
    return pa.table(columns, metadata=_metadata(run))


def metrics_table(run: RunData) -> Any:
    import pyarrow as pa

    columns = {"tick": pa.array(np.arange(run.ticks, dtype=np.int64)), "t": pa.array(run.t)}
    for name, values in run.series.items():
        columns[name] = pa.array(np.asarray(values, dtype=np.float64))
    return pa.table(columns, metadata=_metadata(run))


def _metadata(run: RunData) -> dict[str, str]:
    return {"tether.run_id": run.run_id, "tether.scenario": run.scenario_json}


def write_parquet(run: RunData, out: Path) -> tuple[Path, Path]:
    """Write the trajectory to ``out`` and the metrics beside it; returns both paths."""
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    out.parent.mkdir(parents=True, exist_ok=True)
    metrics = metrics_path(out)
    pq.write_table(trajectory_table(run), out)
    pq.write_table(metrics_table(run), metrics)
    return out, metrics
