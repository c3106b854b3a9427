"""Formation control of single integrators (the paper's section on formation control).

phi_i = gamma_i / (gamma_i^alpha + beta_i)^(1/alpha), with
gamma_i = sum_{j in N_i^f} |q_i - q_j - c_ij|^2 and
beta_i = B_i0 * prod_{j in N_i^f} b_ij * prod_{k in N_i u M_i} B_ik;
the control is u_i = -K grad phi_i. Everything comes from one agent's reading.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from tether_core.barriers import Factor, add_collisions, add_connectivity, product_with_gradient
from tether_core.navigation import phi_and_gradient
from tether_core.reading import SensorReading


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


def boundary_factor(boundary: Sequence[float], delta1: float, into: list[Factor]) -> None:
    """B_i0 from the boundary vector w (nearest boundary point - q_i): d_i0 = |w|."""
    add_collisions([boundary], delta1, into)


def formation_phi(reading: SensorReading, p: FormationParams) -> tuple[float, float, float]:
    """phi_i and grad phi_i (phi, dphi/dx, dphi/dy) for one agent's reading.

    A formation neighbour the sensor cannot see is a broken constraint
    (b_ij = 0): phi_i = 1 and the gradient is zero, so the agent holds still.
    """
    index = {j: k for k, j in enumerate(reading.neighbor_ids)}
    if any(j not in index for j in p._order):
        return 1.0, 0.0, 0.0
    rel = reading.neighbor_rel
    gamma = sx = sy = 0.0
    factors: list[Factor] = []
    boundary_factor(reading.boundary, p.collision_buffer, factors)
    for j in p._order:
        rx, ry = rel[index[j]]
        cx, cy = p.offsets[j]
        ex, ey = -rx - cx, -ry - cy  # q_i - q_j - c_ij
        gamma += ex * ex + ey * ey
        sx += ex
        sy += ey
        add_connectivity(rx, ry, p.sensing_radius, p.connectivity_buffer, factors)
    add_collisions(rel, p.collision_buffer, factors)
    add_collisions(reading.obstacle_rel, p.collision_buffer, factors)
    beta, bx, by = product_with_gradient(factors)
    return phi_and_gradient(gamma, (2.0 * sx, 2.0 * sy), beta, (bx, by), p.alpha)


def formation_control(
    reading: SensorReading, p: FormationParams
) -> tuple[tuple[float, float], float]:
    """u_i = -K grad phi_i, and phi_i for diagnostics."""
    phi, gx, gy = formation_phi(reading, p)
    return (-p.gain * gx, -p.gain * gy), phi
