"""The formation law for a batch of agents at once, equal bit for bit to
:func:`tether_core.formation.formation_control` agent by agent.

Vectorised over agents, never across them: row ``r`` of every array is agent
``r``'s own computation, on its own reading. To keep the floats identical to
the scalar law, each agent's operations happen in the scalar law's order:

* sums and products run column by column (one agent's terms in sequence,
  never numpy's pairwise reductions);
* a constraint factor that is inactive (outside its buffer) sits in the
  product as exactly (1, 0, 0), which leaves prefix and suffix products
  unchanged and adds +0.0 to gradient sums that are never -0.0 (they start at
  +0.0, and a sum of doubles is -0.0 only if every term is);
* powers are C ``pow``'s, as the scalar law's ``**`` gives them
  (tether_core.powers: numpy's power where it agrees with pow bit for bit, the
  element-wise ``**`` elsewhere).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tether_core.formation import FormationParams
from tether_core.geometry import norms
from tether_core.powers import power as _pow
from tether_core.reading import BatchReading


@dataclass(frozen=True)
class FormationBatch:
    """The constants of a batch of agents (same task constants, own desired neighbours)."""

    agents: np.ndarray  # (n,) scenario indices
    desired: np.ndarray  # (n, D) scenario index of each desired neighbour, -1 = none
    offsets: np.ndarray  # (n, D, 2) c_ij, 0 where none
    n_total: int  # agents in the scenario
    alpha: float
    gain: float
    delta1: float
    delta2: float
    radius: float

    @classmethod
    def build(cls, params: Sequence[FormationParams], agents: Sequence[int],
              index: dict[str, int]) -> FormationBatch:
        """From each agent's own :class:`FormationParams` (same constants for all)."""
        width = max((len(p.offsets) for p in params), default=0)
        desired = np.full((len(params), width), -1, dtype=np.intp)
        offsets = np.zeros((len(params), width, 2))
        for r, p in enumerate(params):
            for c, j in enumerate(p._order):  # the scalar law's order: sorted ids
                desired[r, c] = index[j]
                offsets[r, c] = p.offsets[j]
        first = params[0]
        return cls(np.asarray(agents, dtype=np.intp), desired, offsets, len(index), first.alpha,
                   first.gain, first.collision_buffer, first.connectivity_buffer,
                   first.sensing_radius)

    def control(self, b: BatchReading) -> tuple[np.ndarray, np.ndarray]:
        """(controls (n, 2), phi (n,)) for the batch's readings (its agents, in order)."""
        n = b.n
        if np.array_equal(b.agents, self.agents):
            desired, offsets = self.desired, self.offsets
        else:  # some of our agents got no reading this tick
            rows = np.searchsorted(self.agents, b.agents)
            desired, offsets = self.desired[rows], self.offsets[rows]
        rel, found = self._desired_rel(b, desired)
        visible = np.all(found | (desired < 0), axis=1)
        gamma, sx, sy = np.zeros(n), np.zeros(n), np.zeros(n)
        for c in range(desired.shape[1]):
            ex = -rel[:, c, 0] - offsets[:, c, 0]
            ey = -rel[:, c, 1] - offsets[:, c, 1]
            gamma = gamma + (ex * ex + ey * ey)
            sx = sx + ex
            sy = sy + ey
        value, fx, fy = self._factors(b, rel, found, desired.shape[1])
        beta, bx, by = _product_with_gradient(value, fx, fy)
        phi, gx, gy = _phi_and_gradient(gamma, 2.0 * sx, 2.0 * sy, beta, bx, by, self.alpha)
        phi = np.where(visible, phi, 1.0)
        gx = np.where(visible, gx, 0.0)
        gy = np.where(visible, gy, 0.0)
        return np.stack([-self.gain * gx, -self.gain * gy], axis=1), phi

    def _desired_rel(self, b: BatchReading, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_j - p_i of each desired neighbour j the sensor sees, and which it sees."""
        row = np.repeat(np.arange(b.n), np.diff(b.starts))
        seen = row * self.n_total + b.neighbor  # ascending: rows, then neighbours
        want = np.arange(b.n)[:, None] * self.n_total + desired
        at = np.minimum(np.searchsorted(seen, want), max(len(seen) - 1, 0))
        if not len(seen):
            return np.zeros((*desired.shape, 2)), np.zeros(desired.shape, dtype=bool)
        found = (desired >= 0) & (seen[at] == want)
        return np.where(found[..., None], b.neighbor_rel[at], 0.0), found

    def _factors(self, b: BatchReading, rel: np.ndarray, found: np.ndarray, width: int,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, W) factor columns, each row holding its agent's active factors in the
        scalar law's order (B_i0, the b_ij of the desired neighbours, B_ij of every
        neighbour, B_ik of every obstacle), padded with (1, 0, 0).

        Only the factors inside their buffers are computed (a few among thousands of
        pairs), and each row keeps just its own: W is the most any agent has.
        """
        n = b.n
        w_n = int(np.diff(b.starts).max(initial=0))
        parts: list[tuple[np.ndarray, ...]] = []

        def add(rows: np.ndarray, cols: np.ndarray, vec: np.ndarray, d: np.ndarray,
                f: tuple[np.ndarray, np.ndarray], keep: np.ndarray | None = None) -> None:
            v, gx, gy = _distance_factor(*f, vec, d)
            if keep is not None:
                rows, cols, v, gx, gy = rows[keep], cols[keep], v[keep], gx[keep], gy[keep]
            parts.append((rows, cols, v, gx, gy))

        d0 = norms(b.boundary)
        on = np.flatnonzero(d0 < self.delta1)
        add(on, np.zeros(len(on), dtype=np.intp), b.boundary[on], d0[on],
            _collision(d0[on], self.delta1))
        rows_d, cols_d = np.nonzero(found)
        vec_d = rel[rows_d, cols_d]
        dd = norms(vec_d)
        near = np.flatnonzero(dd > self.radius - self.delta2)  # b_ij < 1 only out here
        conn = _connectivity(dd[near], self.radius, self.delta2)
        add(rows_d[near], 1 + cols_d[near], vec_d[near], dd[near], conn, conn[0] < 1.0)
        dn = norms(b.neighbor_rel)
        on = np.flatnonzero(dn < self.delta1)
        row = np.searchsorted(b.starts, on, side="right") - 1
        add(row, 1 + width + on - b.starts[row], b.neighbor_rel[on], dn[on],
            _collision(dn[on], self.delta1))
        do = norms(b.obstacle_rel)
        on = np.flatnonzero(do < self.delta1)
        row = np.searchsorted(b.obstacle_starts, on, side="right") - 1
        add(row, 1 + width + w_n + on - b.obstacle_starts[row], b.obstacle_rel[on], do[on],
            _collision(do[on], self.delta1))
        rows, cols, v, gx, gy = (np.concatenate(x) for x in zip(*parts, strict=True))
        order = np.lexsort((cols, rows))  # each row's factors in the scalar law's order
        return _padded(rows[order], n, v[order], gx[order], gy[order])


def _padded(rows: np.ndarray, n: int, v: np.ndarray, gx: np.ndarray, gy: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Factors (value, gradient) listed by row, ``rows`` ascending, as (n, w) arrays: row
    r's in its first columns in the order given, the rest exact (1, 0, 0)."""
    count = np.bincount(rows, minlength=n)
    first = np.zeros(n + 1, dtype=np.intp)
    np.cumsum(count, out=first[1:])
    place = np.arange(len(rows)) - first[rows]
    w = max(1, int(count.max(initial=0)))
    value, fx, fy = np.ones((n, w)), np.zeros((n, w)), np.zeros((n, w))
    value[rows, place], fx[rows, place], fy[rows, place] = v, gx, gy
    return value, fx, fy


def _collision(d: np.ndarray, delta1: float) -> tuple[np.ndarray, np.ndarray]:
    """barriers.collision, element by element (only used where d < delta1)."""
    sq = delta1 * delta1
    value = -(d * d) / sq + 2.0 * d / delta1
    slope = -2.0 * d / sq + 2.0 / delta1
    inside = d > 0.0
    return np.where(inside, value, 0.0), np.where(inside, slope, 0.0)


def _connectivity(d: np.ndarray, radius: float, delta2: float,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """barriers.connectivity, element by element."""
    s = d + 2.0 * delta2 - radius
    sq = delta2 * delta2
    value = -(s * s) / sq + 2.0 * s / delta2
    slope = -2.0 * s / sq + 2.0 / delta2
    inner, outer = d <= radius - delta2, d >= radius
    return (np.where(inner, 1.0, np.where(outer, 0.0, value)),
            np.where(inner | outer, 0.0, slope))


def _distance_factor(value: np.ndarray, slope: np.ndarray, vec: np.ndarray, d: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """barriers.distance_factor: the gradient -f'(d) (p_k - p_i) / d, 0 at d = 0."""
    positive = d > 0.0
    k = -slope / np.where(positive, d, 1.0)
    return (value, np.where(positive, k * vec[:, 0], 0.0),
            np.where(positive, k * vec[:, 1], 0.0))


def _product_with_gradient(value: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """barriers.product_with_gradient, row by row, in its order of operations."""
    n, w = value.shape
    prefix = np.ones((n, w + 1))
    for c in range(w):
        prefix[:, c + 1] = prefix[:, c] * value[:, c]
    suffix, gx, gy = np.ones(n), np.zeros(n), np.zeros(n)
    for c in range(w - 1, -1, -1):
        others = prefix[:, c] * suffix
        gx = gx + fx[:, c] * others
        gy = gy + fy[:, c] * others
        suffix = suffix * value[:, c]
    return prefix[:, w], gx, gy


def _phi_and_gradient(gamma: np.ndarray, dgx: np.ndarray, dgy: np.ndarray, beta: np.ndarray,
                      dbx: np.ndarray, dby: np.ndarray, alpha: float,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """navigation.phi_and_gradient, element by element (phi 1, gradient 0 where S <= 0)."""
    s = _pow(gamma, alpha) + beta
    ok = s > 0.0
    safe = np.where(ok, s, 1.0)
    phi = np.where(beta == 0.0, 1.0, np.minimum(gamma / _pow(safe, 1.0 / alpha), 1.0))
    scale = _pow(safe, 1.0 + 1.0 / alpha)
    k = gamma / alpha
    gx = (beta * dgx - k * dbx) / scale
    gy = (beta * dgy - k * dby) / scale
    return np.where(ok, phi, 1.0), np.where(ok, gx, 0.0), np.where(ok, gy, 0.0)
