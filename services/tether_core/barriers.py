"""The paper's constraint factors b_ij (connectivity) and B_ik (collision), with derivatives.

Both are piecewise quadratics of a distance d; each function returns the value
and the derivative with respect to d. They work on Python floats: an agent
has a handful of neighbours, and scalar arithmetic on so few values is several
times faster than numpy's per-call overhead.

* ``connectivity(d, R, delta2)`` is b_ij: 1 inside ``R - delta2``, a quadratic
  in the escape region, 0 from ``R`` on. It is C^1 at ``R - delta2``; at ``R``
  it is continuous with one-sided slopes -2/delta2 and 0 (the constraint
  surface, where phi reaches 1).
* ``collision(d, delta1)`` is B_ik (and B_i0, beta_d with d the distance to the
  boundary): a quadratic below ``delta1``, 1 from ``delta1`` on; C^1 at
  ``delta1``, 0 at ``d = 0``. Distances below 0 (an agent outside the
  workspace) are clamped to the constraint value 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# (value, d value / dx, d value / dy) of one constraint factor, w.r.t. the agent's position
Factor = tuple[float, float, float]


def connectivity(d: float, radius: float, delta2: float) -> tuple[float, float]:
    """b_ij and db_ij/dd for sensing radius ``radius`` and buffer ``delta2``."""
    if d <= radius - delta2:
        return 1.0, 0.0
    if d >= radius:
        return 0.0, 0.0
    s = d + 2.0 * delta2 - radius
    sq = delta2 * delta2
    return -(s * s) / sq + 2.0 * s / delta2, -2.0 * s / sq + 2.0 / delta2


def collision(d: float, delta1: float) -> tuple[float, float]:
    """B_ik and dB_ik/dd for collision buffer ``delta1``."""
    if d >= delta1:
        return 1.0, 0.0
    if d <= 0.0:
        return 0.0, 0.0
    sq = delta1 * delta1
    return -(d * d) / sq + 2.0 * d / delta1, -2.0 * d / sq + 2.0 / delta1


def distance_factor(value: float, slope: float, rx: float, ry: float, d: float) -> Factor:
    """A factor f(|p_k - p_i|) with its gradient w.r.t. p_i: -f'(d) (p_k - p_i) / d."""
    if d <= 0.0:
        return value, 0.0, 0.0
    k = -slope / d
    return value, k * rx, k * ry


def add_connectivity(rx: float, ry: float, radius: float, delta2: float,
                     into: list[Factor]) -> None:
    """Append b_ij for a neighbour at p_j - p_i = (rx, ry) if it is in the escape region."""
    d = math.sqrt(rx * rx + ry * ry)
    b, slope = connectivity(d, radius, delta2)
    if b < 1.0:  # b = 1 with zero slope otherwise: leaves the product unchanged
        into.append(distance_factor(b, slope, rx, ry, d))


def add_collisions(rel: Sequence[Sequence[float]], delta1: float, into: list[Factor]) -> None:
    """Append B_ik for every point in ``rel`` (p_k - p_i) that is inside the buffer."""
    for rx, ry in rel:
        d = math.sqrt(rx * rx + ry * ry)
        if d < delta1:
            into.append(distance_factor(*collision(d, delta1), rx, ry, d))


def product_with_gradient(factors: list[Factor]) -> tuple[float, float, float]:
    """beta = prod f_k and grad beta = sum_k grad f_k * prod_{l != k} f_l.

    Computed with prefix and suffix products rather than beta / f_k, so that a
    factor that is exactly 0 (a touched constraint) still gives the right gradient.
    """
    n = len(factors)
    prefix = [1.0] * (n + 1)
    for k, f in enumerate(factors):
        prefix[k + 1] = prefix[k] * f[0]
    suffix = 1.0
    gx = gy = 0.0
    for k in range(n - 1, -1, -1):
        others = prefix[k] * suffix
        gx += factors[k][1] * others
        gy += factors[k][2] * others
        suffix *= factors[k][0]
    return prefix[n], gx, gy
