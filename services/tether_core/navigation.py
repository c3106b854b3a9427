"""The navigation function phi = gamma / (gamma^alpha + beta)^(1/alpha) and its gradient."""

from __future__ import annotations


def phi_and_gradient(
    gamma: float, dgamma: tuple[float, float], beta: float, dbeta: tuple[float, float],
    alpha: float,
) -> tuple[float, float, float]:
    """phi, and grad phi = (beta grad gamma - (gamma/alpha) grad beta) / S^(1 + 1/alpha),
    S = gamma^alpha + beta; returned as (phi, dphi/dx, dphi/dy).

    ``beta`` may be any product of constraint factors (for the dipolar function
    it is H_d * beta_d, with its gradient). Where gamma and beta vanish together
    (excluded by the paper's assumptions, reachable only by touching a
    constraint exactly at the goal) phi is taken as 1 with zero gradient: the
    agent stops rather than dividing by zero.
    """
    s = gamma**alpha + beta
    if s <= 0.0:
        return 1.0, 0.0, 0.0
    # gamma / (gamma^alpha)^(1/alpha) can round to 1 + 1 ulp; on a constraint phi is 1 exactly.
    phi = 1.0 if beta == 0.0 else min(gamma / s ** (1.0 / alpha), 1.0)
    scale = s ** (1.0 + 1.0 / alpha)
    k = gamma / alpha
    return (
        phi,
        (beta * dgamma[0] - k * dbeta[0]) / scale,
        (beta * dgamma[1] - k * dbeta[1]) / scale,
    )
