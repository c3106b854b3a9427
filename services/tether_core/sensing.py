"""The range sensor: what each agent sees of the true state (world side, pure numpy).

An agent's reading holds only local information (DESIGN.md): relative
positions (and, for unicycles, relative headings) of the agents within the
sensing radius, relative positions of the obstacles within it, the vector to
the nearest point of the workspace boundary, its own compass heading and, for
informed agents only, its own absolute position.

Neighbours are found with a k-d tree (O(N log N)), then every candidate is
re-tested with :func:`tether_core.geometry.norms`, so inclusion (d <= R_s)
agrees to the last bit with the distances the controllers compute.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from tether_core.geometry import FloatArray, norms, wrap_angles

# The tree is only a candidate filter; this slack keeps it from missing a pair
# whose exact distance is R_s while its own arithmetic says a hair more.
_TREE_SLACK = 1e-9


@dataclass(frozen=True)
class SensorReading:
    """One agent's reading at one tick. Arrays are float64; neighbours in agent order."""

    tick: int
    t: float
    neighbor_ids: tuple[str, ...]
    neighbor_rel: FloatArray  # (n, 2): p_j - p_i
    neighbor_heading: FloatArray  # (n,): wrap(theta_j - theta_i); zeros for single integrators
    obstacle_rel: FloatArray  # (m, 2): p_k - p_i
    boundary: FloatArray  # (2,): nearest boundary point - p_i
    heading: float  # own compass heading theta_i
    position: FloatArray | None = None  # (2,): own absolute position, informed agents only


@dataclass(frozen=True)
class SensorModel:
    """The world's sensor for a fixed scene: workspace disk, obstacles, who is informed."""

    agent_ids: tuple[str, ...]
    workspace_radius: float
    sensing_radius: float
    obstacles: FloatArray  # (M, 2)
    informed: tuple[bool, ...]
    _obstacle_tree: cKDTree | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        tree = cKDTree(self.obstacles) if len(self.obstacles) else None
        object.__setattr__(self, "_obstacle_tree", tree)

    def neighbor_pairs(self, positions: FloatArray) -> tuple[np.ndarray, np.ndarray]:
        """Directed pairs (i, j), i != j, with |p_j - p_i| <= R_s, sorted by i then j."""
        tree = cKDTree(positions)
        pairs = tree.query_pairs(self.sensing_radius * (1.0 + _TREE_SLACK), output_type="ndarray")
        if len(pairs) == 0:
            empty = np.zeros(0, dtype=np.intp)
            return empty, empty
        i = np.concatenate([pairs[:, 0], pairs[:, 1]])
        j = np.concatenate([pairs[:, 1], pairs[:, 0]])
        keep = norms(positions[j] - positions[i]) <= self.sensing_radius
        i, j = i[keep], j[keep]
        order = np.lexsort((j, i))
        return i[order], j[order]

    def read(
        self,
        tick: int,
        t: float,
        pose: FloatArray,
        pairs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> list[SensorReading]:
        """Every agent's reading for the state ``pose`` (N, 3) at tick ``tick``.

        ``pairs`` may pass in :meth:`neighbor_pairs` of the same state, computed once.
        """
        positions = np.ascontiguousarray(pose[:, :2])
        headings = pose[:, 2]
        n = len(positions)
        pi, pj = self.neighbor_pairs(positions) if pairs is None else pairs
        starts = np.searchsorted(pi, np.arange(n + 1))
        rel_all = positions[pj] - positions[pi]
        head_all = wrap_angles(headings[pj] - headings[pi])
        boundary = self._boundary_vectors(positions)
        obstacle_lists = self._obstacles_near(positions)
        readings = []
        for a in range(n):
            lo, hi = starts[a], starts[a + 1]
            readings.append(
                SensorReading(
                    tick=tick,
                    t=t,
                    neighbor_ids=tuple(self.agent_ids[j] for j in pj[lo:hi]),
                    neighbor_rel=rel_all[lo:hi].copy(),
                    neighbor_heading=head_all[lo:hi].copy(),
                    obstacle_rel=obstacle_lists[a],
                    boundary=boundary[a],
                    heading=float(headings[a]),
                    position=positions[a].copy() if self.informed[a] else None,
                )
            )
        return readings

    def _boundary_vectors(self, positions: FloatArray) -> FloatArray:
        """Nearest boundary point minus position; at the exact centre, +x by convention."""
        r = norms(positions)
        out = np.empty_like(positions)
        centre = r == 0.0
        scale = np.where(centre, 1.0, self.workspace_radius / np.where(centre, 1.0, r))
        out[:] = positions * scale[:, None] - positions
        out[centre] = (self.workspace_radius, 0.0)
        return out

    def _obstacles_near(self, positions: FloatArray) -> list[FloatArray]:
        tree = self._obstacle_tree
        if tree is None:
            return [np.zeros((0, 2)) for _ in range(len(positions))]
        lists = tree.query_ball_point(positions, self.sensing_radius * (1.0 + _TREE_SLACK))
        out = []
        for a, ks in enumerate(lists):
            ks = np.array(sorted(ks), dtype=np.intp)
            rel = self.obstacles[ks] - positions[a] if len(ks) else np.zeros((0, 2))
            out.append(rel[norms(rel) <= self.sensing_radius] if len(ks) else rel)
        return out
