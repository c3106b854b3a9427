"""The range sensor: what each agent sees of the true state (world side).

An agent's reading holds only local information (DESIGN.md): relative
positions (and, for unicycles, relative headings) of the agents within the
sensing radius, relative positions of the obstacles within it, the vector to
the nearest point of the workspace boundary, its own compass heading and, for
informed agents only, its own absolute position.

Candidate pairs come from all pairs for small groups and from a k-d tree
(O(N log N)) for large ones; either way every candidate is re-tested with
:func:`tether_core.geometry.norms`, so inclusion (d <= R_s) is the same bit for
bit whichever way it was found, and agrees with the distances the controllers
compute (``math.sqrt(x * x + y * y)``, the same IEEE operations).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from tether_core.geometry import FloatArray, norms, wrap_angles
from tether_core.reading import BatchReading, SensorReading

# Up to this many agents (or agent-obstacle pairs / 64) all pairs are cheaper than a tree.
DENSE_MAX = 256
# The tree is only a candidate filter; this slack keeps it from missing a pair
# whose exact distance is R_s while its own arithmetic says a hair more.
_TREE_SLACK = 1e-9

Pairs = tuple[np.ndarray, np.ndarray]


@cache
def upper_pairs(n: int) -> Pairs:
    """All pairs i < j of n agents (cached per n)."""
    i, j = np.triu_indices(n, 1)
    return i.astype(np.intp), j.astype(np.intp)


def close_pairs(positions: FloatArray, radius: float) -> Pairs:
    """Pairs (i < j) with |p_j - p_i| <= radius, each found exactly."""
    i, j, _ = close_pairs_with_distance(positions, radius)
    return i, j


def close_pairs_with_distance(positions: FloatArray, radius: float,
                              ) -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """:func:`close_pairs` and each pair's distance |p_j - p_i|."""
    n = len(positions)
    if n <= DENSE_MAX:
        i, j = upper_pairs(n)
    else:
        from scipy.spatial import cKDTree

        found = cKDTree(positions).query_pairs(radius * (1.0 + _TREE_SLACK), output_type="ndarray")
        i, j = found[:, 0].astype(np.intp), found[:, 1].astype(np.intp)
    d = norms(np.take(positions, j, axis=0) - np.take(positions, i, axis=0))
    keep = d <= radius
    return i[keep], j[keep], d[keep]


@dataclass(frozen=True)
class SensorModel:
    """The world's sensor for a fixed scene: workspace disk, obstacles, who is informed."""

    agent_ids: tuple[str, ...]
    workspace_radius: float
    sensing_radius: float
    obstacles: FloatArray  # (M, 2)
    informed: tuple[bool, ...]
    _obstacle_tree: Any = field(init=False, repr=False, compare=False)
    _informed: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        tree = None
        if len(self.obstacles) > DENSE_MAX // 4:
            from scipy.spatial import cKDTree

            tree = cKDTree(self.obstacles)
        object.__setattr__(self, "_obstacle_tree", tree)
        object.__setattr__(self, "_informed", np.array(self.informed, dtype=bool))

    def neighbor_pairs(self, positions: FloatArray) -> Pairs:
        """Directed pairs (i, j), i != j, with |p_j - p_i| <= R_s, sorted by i then j."""
        return self.scan(positions)[0]

    def scan(self, positions: FloatArray) -> tuple[Pairs, float]:
        """:meth:`neighbor_pairs`, and the distance of the nearest pair among them (inf if
        there is none)."""
        i, j, d = close_pairs_with_distance(positions, self.sensing_radius)
        n = len(positions)
        # One sort of i * n + j (unique keys) orders the pairs as a lexsort would, faster.
        key = np.sort(np.concatenate([i * n + j, j * n + i]))
        return (key // n, key % n), float(d.min()) if len(d) else float("inf")

    def read(self, tick: int, t: float, pose: FloatArray, pairs: Pairs | None = None,
             ) -> list[SensorReading]:
        """Every agent's reading for the state ``pose`` (N, 3) at tick ``tick``.

        ``pairs`` may pass in :meth:`neighbor_pairs` of the same state, computed once.
        """
        return self.read_batch(tick, t, pose, pairs).readings(self.agent_ids)

    def read_batch(self, tick: int, t: float, pose: FloatArray, pairs: Pairs | None = None,
                   obstacles: Pairs | None = None, neighbor_rel: FloatArray | None = None,
                   obstacle_rel: FloatArray | None = None) -> BatchReading:
        """The same readings as :meth:`read`, as one batch of flat arrays.

        ``obstacles`` may pass in :meth:`obstacle_pairs` of the same state, and
        ``neighbor_rel``, ``obstacle_rel`` the relative positions of the given pairs
        (p_j - p_i, o_k - p_i), computed with them.
        """
        positions = np.ascontiguousarray(pose[:, :2])
        n = len(positions)
        pi, pj = self.neighbor_pairs(positions) if pairs is None else pairs
        agent, k = self.obstacle_pairs(positions) if obstacles is None else obstacles
        everyone = np.arange(n + 1)
        informed = self._informed
        return BatchReading(
            tick=tick, t=t, agents=np.arange(n, dtype=np.intp),
            starts=np.searchsorted(pi, everyone).astype(np.intp), neighbor=pj.astype(np.intp),
            neighbor_rel=(np.take(positions, pj, axis=0) - np.take(positions, pi, axis=0)
                          if neighbor_rel is None else neighbor_rel),
            neighbor_heading=self._relative_headings(pose, pi, pj),
            obstacle_starts=np.searchsorted(agent, everyone).astype(np.intp),
            obstacle_rel=(np.take(self.obstacles, k, axis=0) - np.take(positions, agent, axis=0)
                          if obstacle_rel is None else obstacle_rel),
            boundary=self._boundary_vectors(positions),
            heading=np.array(pose[:, 2], dtype=np.float64),
            informed=informed,
            position=np.where(informed[:, None], positions, 0.0),
        )

    @staticmethod
    def _relative_headings(pose: FloatArray, pi: np.ndarray, pj: np.ndarray) -> FloatArray:
        """wrap(theta_j - theta_i); exactly 0.0 when every heading is 0 (single
        integrators), as wrap_angles(0.0) is, without computing it per pair."""
        if not np.any(pose[:, 2]):
            return np.zeros(len(pi))
        return wrap_angles(pose[pj, 2] - pose[pi, 2])

    def _boundary_vectors(self, positions: FloatArray) -> FloatArray:
        """Nearest boundary point minus position; at the exact centre, +x by convention."""
        r = norms(positions)
        centre = r == 0.0
        scale = self.workspace_radius / np.where(centre, 1.0, r)
        out = positions * scale[:, None] - positions
        out[centre] = (self.workspace_radius, 0.0)
        return out

    def obstacle_pairs(self, positions: FloatArray) -> Pairs:
        """(agent, obstacle) pairs within R_s, sorted by agent then obstacle."""
        if len(self.obstacles) == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        if self._obstacle_tree is None:
            rel = self.obstacles[None, :, :] - positions[:, None, :]
            d = np.sqrt(rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1])
            agent, k = np.nonzero(d <= self.sensing_radius)
            return agent.astype(np.intp), k.astype(np.intp)
        from scipy.spatial import cKDTree

        found = cKDTree(positions).sparse_distance_matrix(
            self._obstacle_tree, self.sensing_radius * (1.0 + _TREE_SLACK), output_type="ndarray")
        agent, k = found["i"].astype(np.intp), found["j"].astype(np.intp)
        keep = norms(self.obstacles[k] - positions[agent]) <= self.sensing_radius
        m = len(self.obstacles)
        key = np.sort(agent[keep] * m + k[keep])  # by agent, then obstacle order
        return key // m, key % m
