"""The paper's constraint factors b_ij (connectivity) and B_ik (collision), with derivatives.

Both are piecewise quadratics of a distance d. Each function returns the value
and the derivative with respect to d, vectorised over an array of distances.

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

import numpy as np

from tether_core.geometry import FloatArray


def connectivity(d: FloatArray, radius: float, delta2: float) -> tuple[FloatArray, FloatArray]:
    """b_ij and db_ij/dd for sensing radius ``radius`` and buffer ``delta2``."""
    s = d + 2.0 * delta2 - radius
    ring = (d > radius - delta2) & (d < radius)
    value = np.where(d <= radius - delta2, 1.0, 0.0)
    value = np.where(ring, -(s * s) / (delta2 * delta2) + 2.0 * s / delta2, value)
    slope = np.where(ring, -2.0 * s / (delta2 * delta2) + 2.0 / delta2, 0.0)
    return value, slope


def collision(d: FloatArray, delta1: float) -> tuple[FloatArray, FloatArray]:
    """B_ik and dB_ik/dd for collision buffer ``delta1``."""
    near = (d > 0.0) & (d < delta1)
    value = np.where(d >= delta1, 1.0, 0.0)
    value = np.where(near, -(d * d) / (delta1 * delta1) + 2.0 * d / delta1, value)
    slope = np.where(near, -2.0 * d / (delta1 * delta1) + 2.0 / delta1, 0.0)
    return value, slope


def product_with_gradient(values: FloatArray, grads: FloatArray) -> tuple[float, FloatArray]:
    """beta = prod f_k and grad beta = sum_k grad f_k * prod_{l != k} f_l.

    Computed with prefix and suffix products rather than beta / f_k, so that a
    factor that is exactly 0 (a touched constraint) still gives the right gradient.
    ``values`` is (n,), ``grads`` is (n, 2).
    """
    n = values.shape[0]
    if n == 0:
        return 1.0, np.zeros(2)
    prefix = np.ones(n)
    suffix = np.ones(n)
    if n > 1:
        prefix[1:] = np.cumprod(values[:-1])
        suffix[:-1] = np.cumprod(values[::-1][:-1])[::-1]
    others = prefix * suffix
    beta = float(prefix[-1] * values[-1])
    return beta, (grads * others[:, None]).sum(axis=0)
