"""Builds sensor readings from hand-made worlds, for the control-law tests (no bus, no schema)."""

from __future__ import annotations

import numpy as np

from tether_core.reading import SensorReading
from tether_core.sensing import SensorModel


def reading_for(
    me: np.ndarray,
    others: np.ndarray,
    obstacles: np.ndarray | None = None,
    *,
    workspace_radius: float = 10.0,
    sensing_radius: float = 2.0,
    heading: float = 0.0,
    informed: bool = False,
    tick: int = 0,
) -> SensorReading:
    """Agent "a0" at ``me`` (2,) among agents "a1".. at ``others`` (n, 2)."""
    pos = np.vstack([me.reshape(1, 2), others.reshape(-1, 2)])
    pose = np.zeros((len(pos), 3))
    pose[:, :2] = pos
    pose[0, 2] = heading
    ids = tuple(f"a{k}" for k in range(len(pos)))
    model = SensorModel(
        agent_ids=ids,
        workspace_radius=workspace_radius,
        sensing_radius=sensing_radius,
        obstacles=np.zeros((0, 2)) if obstacles is None else obstacles.reshape(-1, 2),
        informed=(informed,) + (False,) * (len(pos) - 1),
    )
    return model.read(tick, tick * 0.1, pose)[0]


def central_difference(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central finite difference of a scalar function of a 2-vector."""
    g = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        g[k] = (f(x + e) - f(x - e)) / (2 * h)
    return g
