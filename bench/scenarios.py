"""Generated scenarios for the scale benchmarks: N agents on a square grid.

* ``formation(n)``: single integrators whose desired shape is a grid of
  spacing 0.8 m (as in uf_formation) with its 4-neighbour edges; they start on
  the grid shrunk to 0.95 with a seeded N(0, 0.03 m) jitter, so the start
  holds the desired graph, is connected and collision-free; obstacles sit at
  every seventh cell centre.
* ``rendezvous(n)``: unicycles on a 0.9 m grid with a seeded N(0, 0.02 m)
  jitter and random headings, the first one informed, the goal at the grid's
  centre. (On a 1.0 m grid robots two cells apart sit at exactly R_s, where
  the connectivity barrier is zero: no follower would ever move.)

Both keep R_s = 2 m, so each agent sees about a dozen neighbours whatever N is,
and the workspace grows with the grid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _grid(n: int, spacing: float) -> np.ndarray:
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    xy = np.stack([k % side, k // side], axis=1).astype(float) * spacing
    return xy - xy.mean(axis=0)


def _ids(n: int) -> list[str]:
    return [f"a{k}" for k in range(n)]


def formation(n: int, duration: float = 2.0, seed: int = 0) -> dict[str, Any]:
    shape = _grid(n, 0.8)
    ids = _ids(n)
    side = math.ceil(math.sqrt(n))
    edges = [[ids[k], ids[k + 1]] for k in range(n - 1) if (k + 1) % side]
    edges += [[ids[k], ids[k + side]] for k in range(n - side)]
    rng = np.random.default_rng(seed)
    start = shape * 0.95 + rng.normal(0.0, 0.03, shape.shape)
    cells = shape[(np.arange(n) % 7 == 3)] + 0.4
    extent = float(np.abs(shape).max())
    return {
        "name": f"grid_formation_{n}",
        "seed": seed,
        "time": {"dt": 0.1, "duration": duration},
        "world": {"workspace_radius": round(extent * 1.5 + 5.0, 3), "sensing_radius": 2.0,
                  "obstacles": cells.round(6).tolist()},
        "task": {"kind": "formation", "alpha": 1.5, "gain": 1.0, "collision_buffer": 0.3,
                 "connectivity_buffer": 0.4, "tolerance": 1e-3,
                 "shape": {a: p.round(6).tolist() for a, p in zip(ids, shape, strict=True)},
                 "edges": edges},
        "agents": [{"id": a, "dynamics": "single_integrator", "start": p.round(6).tolist()}
                   for a, p in zip(ids, start, strict=True)],
    }


def rendezvous(n: int, duration: float = 2.0, seed: int = 0) -> dict[str, Any]:
    ids = _ids(n)
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-math.pi, math.pi, n)
    xy = _grid(n, 0.9) + rng.normal(0.0, 0.02, (n, 2))
    extent = float(np.abs(xy).max())
    return {
        "name": f"grid_rendezvous_{n}",
        "seed": seed,
        "time": {"dt": 0.1, "duration": duration},
        "world": {"workspace_radius": round(extent * 1.5 + 5.0, 3), "sensing_radius": 2.0,
                  "obstacles": []},
        "task": {"kind": "rendezvous", "goal": [0.0, 0.0], "goal_heading": 0.0,
                 "informed": [ids[0]]},
        "agents": [{"id": a, "dynamics": "unicycle",
                    "start": [round(float(x), 6), round(float(y), 6), round(float(t), 6)]}
                   for a, (x, y), t in zip(ids, xy, theta, strict=True)],
    }


GENERATORS = {"formation": formation, "rendezvous": rendezvous}
