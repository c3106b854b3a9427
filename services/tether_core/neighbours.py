"""Who is near whom in a run's successive states, reusing the last search (Verlet lists).

The sensor's pairs (agent-agent and agent-obstacle, d <= R_s) of one state, as
:meth:`tether_core.sensing.SensorModel.scan` and ``obstacle_pairs`` find them
from nothing, for a run whose agents move a little from one state to the next.
The k-d tree search runs within R_s plus a margin m, and its candidates are
kept; each state re-tests them exactly (the sensor's own formula,
:func:`tether_core.geometry.norms`) until an agent has moved more than m/2
since the search. Two agents within R_s now were within R_s + m then, and an
agent and a (fixed) obstacle within R_s + m/2: no pair is missed, and every
pair found is found by the same arithmetic, so the pairs and their distances
are the same bits as a search from nothing (tests/test_scale_paths.py).

The candidates are kept both ways and sorted (i, then j), so that a state's
pairs come out of one boolean selection, already in the sensor's order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tether_core.geometry import FloatArray, norms
from tether_core.sensing import DENSE_MAX, Pairs, SensorModel

# The search margin, as a fraction of R_s: ~20% more candidates to re-test than
# there are pairs, a new search after an agent has moved R_s / 20.
MARGIN = 0.1
# Slack on the search radii, as in tether_core.sensing: the tree's own arithmetic may
# put a pair at exactly the radius a hair beyond it.
_SLACK = 1e-9


@dataclass(frozen=True)
class Scan:
    """One state's pairs: agent pairs (both ways, sorted), the nearest pair's distance,
    agent-obstacle pairs (sorted) and, when found here, the readings' relative
    positions of both (None: the sensor computes them)."""

    pairs: Pairs
    nearest: float
    obstacles: Pairs
    neighbor_rel: FloatArray | None = None
    obstacle_rel: FloatArray | None = None


class NeighbourLists:
    """The sensor's pairs of each state of one run, for more than DENSE_MAX agents
    (below, the sensor's all-pairs test is as cheap; it is used as it is)."""

    def __init__(self, sensor: SensorModel) -> None:
        self.sensor = sensor
        self.margin = MARGIN * sensor.sensing_radius
        self._at: FloatArray | None = None  # the positions of the last search
        self._pairs = _Candidates.empty()
        self._obstacles = _Candidates.empty()
        self.searches = 0

    def scan(self, positions: FloatArray) -> Scan:
        """The state's pairs, exactly as ``sensor.scan(positions)`` and
        ``sensor.obstacle_pairs(positions)`` give them."""
        sensor = self.sensor
        if len(positions) <= DENSE_MAX:
            pairs, nearest = sensor.scan(positions)
            return Scan(pairs, nearest, sensor.obstacle_pairs(positions))
        if self._stale(positions):
            self._search(positions)
        radius = sensor.sensing_radius
        keep, d, rel = self._pairs.within(positions, positions, radius)
        pairs = self._pairs.select(keep)
        nearest = float(d[keep].min()) if len(pairs[0]) else float("inf")
        if len(sensor.obstacles) == 0:
            none = np.zeros(0, dtype=np.intp)
            return Scan(pairs, nearest, (none, none), rel[keep], np.zeros((0, 2)))
        near, _, obstacle_rel = self._obstacles.within(positions, sensor.obstacles, radius)
        return Scan(pairs, nearest, self._obstacles.select(near), rel[keep], obstacle_rel[near])

    def _stale(self, positions: FloatArray) -> bool:
        if self._at is None or len(self._at) != len(positions):
            return True
        moved = norms(positions - self._at)
        return not float(moved.max()) <= self.margin / 2

    def _search(self, positions: FloatArray) -> None:
        from scipy.spatial import cKDTree

        self.searches += 1
        self._at = positions.copy()
        reach = (self.sensor.sensing_radius + self.margin) * (1.0 + _SLACK)
        tree = cKDTree(positions)
        found = tree.query_pairs(reach, output_type="ndarray").astype(np.intp)
        i, j = found[:, 0], found[:, 1]
        self._pairs = _Candidates.sorted(np.concatenate([i, j]), np.concatenate([j, i]),
                                         len(positions))
        obstacles = self.sensor.obstacles
        if len(obstacles):
            close = tree.sparse_distance_matrix(cKDTree(obstacles), reach, output_type="ndarray")
            self._obstacles = _Candidates.sorted(close["i"].astype(np.intp),
                                                 close["j"].astype(np.intp), len(obstacles))


class _Candidates:
    """Candidate pairs (a, b), sorted by a then b: rows of a state's first set of
    points, and of its second (the agents again, or the obstacles)."""

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        self.a, self.b = a, b

    @classmethod
    def empty(cls) -> _Candidates:
        return cls(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))

    @classmethod
    def sorted(cls, a: np.ndarray, b: np.ndarray, width: int) -> _Candidates:
        key = np.sort(a * width + b)  # unique keys: sorting them sorts the pairs
        return cls(key // width, key % width)

    def within(self, first: FloatArray, second: FloatArray, radius: float,
               ) -> tuple[np.ndarray, FloatArray, FloatArray]:
        """Which candidates are within ``radius`` now, and every candidate's distance
        |second[b] - first[a]| and vector second[b] - first[a] (the sensor's formula and
        operand order: the readings' relative positions are these same vectors)."""
        rel = np.take(second, self.b, axis=0) - np.take(first, self.a, axis=0)
        d = norms(rel)
        return d <= radius, d, rel

    def select(self, keep: np.ndarray) -> Pairs:
        return self.a[keep], self.b[keep]
