"""The navigation function phi = gamma / (gamma^alpha + beta)^(1/alpha) and its gradient."""

from __future__ import annotations

import numpy as np

from tether_core.geometry import FloatArray


def phi_and_gradient(
    gamma: float, dgamma: FloatArray, beta: float, dbeta: FloatArray, alpha: float
) -> tuple[float, FloatArray]:
    """phi, and grad phi = (beta grad gamma - (gamma/alpha) grad beta) / S^(1 + 1/alpha),
    S = gamma^alpha + beta.

    ``beta`` may be any product of constraint factors (for the dipolar function
    it is H_d * beta_d, with its gradient). Where gamma and beta vanish together
    (excluded by the paper's assumptions, reachable only by touching a
    constraint exactly at the goal) phi is taken as 1 with zero gradient: the
    agent stops rather than dividing by zero.
    """
    s = gamma**alpha + beta
    if s <= 0.0:
        return 1.0, np.zeros(2)
    # gamma / (gamma^alpha)^(1/alpha) can round to 1 + 1 ulp; on a constraint phi is 1 exactly.
    phi = 1.0 if beta == 0.0 else min(gamma / s ** (1.0 / alpha), 1.0)
    grad = (beta * dgamma - (gamma / alpha) * dbeta) / s ** (1.0 + 1.0 / alpha)
    return float(phi), grad
