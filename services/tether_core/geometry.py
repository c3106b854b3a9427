"""Small geometric helpers shared by the world and the controllers (pure, no I/O)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

TWO_PI = 2.0 * math.pi

FloatArray = NDArray[np.float64]


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi], the range the paper uses for theta and theta_d."""
    r = (a + math.pi) % TWO_PI - math.pi
    # The modulo maps odd multiples of pi to -pi; the paper's interval is closed at +pi.
    return math.pi if r == -math.pi else r


def wrap_angles(a: FloatArray) -> FloatArray:
    """Vectorised :func:`wrap_angle`, element for element the same result."""
    r = np.mod(a + math.pi, TWO_PI) - math.pi
    return np.where(r == -math.pi, math.pi, r)


def norms(v: FloatArray) -> FloatArray:
    """Row norms of an (n, 2) array, computed the same way everywhere (world and agents).

    The sensor's inclusion test and the controllers' distances must agree to the
    last bit, so every distance in Tether goes through this one formula.
    """
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])

