"""Formation control of single integrators (the paper's section on formation control).

phi_i = gamma_i / (gamma_i^alpha + beta_i)^(1/alpha), with
gamma_i = sum_{j in N_i^f} |q_i - q_j - c_ij|^2 and
beta_i = B_i0 * prod_{j in N_i^f} b_ij * prod_{k in N_i u M_i} B_ik;
the control is u_i = -K grad phi_i. Everything comes from one agent's reading.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tether_core.barriers import collision, connectivity, product_with_gradient
from tether_core.geometry import FloatArray, norms
from tether_core.navigation import phi_and_gradient
from tether_core.sensing import SensorReading


@dataclass(frozen=True)
class FormationParams:
    """What agent i knows of the task: its desired offsets c_ij and the law's constants."""

    offsets: dict[str, tuple[float, float]]  # j -> c_ij = shape[i] - shape[j], j in N_i^f
    alpha: float
    gain: float
    collision_buffer: float  # delta_1
    connectivity_buffer: float  # delta_2
    sensing_radius: float  # R_c = R_s
    _order: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_order", tuple(sorted(self.offsets)))


def _distance_factors(
    rel: FloatArray, d: FloatArray, value: FloatArray, slope: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Keep the active factors (value < 1) and their gradients w.r.t. q_i.

    d/dq_i of f(|q_k - q_i|) = f'(d) * (q_i - q_k) / d = -f'(d) * rel / d.
    Factors equal to 1 have zero slope and leave the product unchanged, so
    dropping them changes no bit of beta or its gradient.
    """
    active = value < 1.0
    rel, d, value, slope = rel[active], d[active], value[active], slope[active]
    safe = np.where(d > 0.0, d, 1.0)
    grads = -(slope / safe)[:, None] * rel
    return value, grads


def boundary_factor(boundary: FloatArray, delta1: float) -> tuple[FloatArray, FloatArray]:
    """B_i0 from the boundary vector w (nearest boundary point - q_i): d_i0 = |w|."""
    rel = boundary.reshape(1, 2)
    d = norms(rel)
    value, slope = collision(d, delta1)
    return _distance_factors(rel, d, value, slope)


def formation_phi(reading: SensorReading, p: FormationParams) -> tuple[float, FloatArray]:
    """phi_i and grad phi_i for one agent's reading.

    A formation neighbour the sensor cannot see is a broken constraint
    (b_ij = 0): phi_i = 1 and the gradient is zero, so the agent holds still.
    """
    index = {j: k for k, j in enumerate(reading.neighbor_ids)}
    if any(j not in index for j in p._order):
        return 1.0, np.zeros(2)
    rel = reading.neighbor_rel
    d = norms(rel)
    f_idx = np.array([index[j] for j in p._order], dtype=np.intp)
    c = np.array([p.offsets[j] for j in p._order], dtype=np.float64).reshape(-1, 2)
    err = -rel[f_idx] - c  # q_i - q_j - c_ij
    gamma = float((err * err).sum())
    dgamma = 2.0 * err.sum(axis=0)

    b_val, b_slope = connectivity(d[f_idx], p.sensing_radius, p.connectivity_buffer)
    factors = [
        boundary_factor(reading.boundary, p.collision_buffer),
        _distance_factors(rel[f_idx], d[f_idx], b_val, b_slope),
        _distance_factors(rel, d, *collision(d, p.collision_buffer)),
    ]
    obs = reading.obstacle_rel
    if len(obs):
        d_obs = norms(obs)
        factors.append(_distance_factors(obs, d_obs, *collision(d_obs, p.collision_buffer)))
    values = np.concatenate([f[0] for f in factors])
    grads = np.concatenate([f[1] for f in factors]).reshape(-1, 2)
    beta, dbeta = product_with_gradient(values, grads)
    return phi_and_gradient(gamma, dgamma, beta, dbeta, p.alpha)


def formation_control(reading: SensorReading, p: FormationParams) -> tuple[FloatArray, float]:
    """u_i = -K grad phi_i, and phi_i for diagnostics."""
    phi, grad = formation_phi(reading, p)
    return -p.gain * grad, phi
