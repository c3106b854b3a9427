"""Rendezvous of unicycles with one informed robot (the paper's nonholonomic section).

Informed robots follow the dipolar navigation function
phi_d = gamma_d / (gamma_d^alpha + H_d * beta_d)^(1/alpha), gamma_d = |p - p*|^2,
H_d = eps + ((p - p*) . n_d)^2, beta_d = B(d_i0); followers follow the consensus
function phi_f = gamma_i / (gamma_i^alpha + beta_i)^(1/alpha) over every sensed
neighbour. Both steer with theta_d = atan2(-dphi/dy, -dphi/dx),
v = k_v |grad phi| cos(theta - theta_d), w = -k_w (theta - theta_d) + d(theta_d)/dt.

``heading_mode: reverse`` (docs/heading.md) changes two things so that theta*
is reached: a robot may drive backwards, choosing of the two headings along the
flow line the one nearer its current heading (so a robot reaching the goal from
the side where (p - p*) . n_d > 0 arrives facing n_d, not -n_d), and followers
add an orientation term that pulls their heading toward their neighbours'
as their position error vanishes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tether_core.barriers import Factor, add_connectivity, product_with_gradient
from tether_core.formation import boundary_factor
from tether_core.geometry import wrap_angle
from tether_core.navigation import phi_and_gradient
from tether_core.reading import SensorReading


@dataclass(frozen=True)
class RendezvousParams:
    """What robot i knows: the law's constants and, if informed, the goal."""

    informed: bool
    goal: tuple[float, float]
    goal_heading: float
    alpha: float
    epsilon: float
    gain_linear: float
    gain_angular: float
    collision_buffer: float
    connectivity_buffer: float
    sensing_radius: float
    heading_mode: str = "paper"


def dipolar_phi(reading: SensorReading, p: RendezvousParams) -> tuple[float, float, float]:
    """phi_d and its gradient for an informed robot (it knows its own position)."""
    if reading.position is None:
        raise ValueError("an informed robot's reading must carry its own position")
    ex = reading.position[0] - p.goal[0]
    ey = reading.position[1] - p.goal[1]
    nx, ny = math.cos(p.goal_heading), math.sin(p.goal_heading)
    gamma = ex * ex + ey * ey
    s = ex * nx + ey * ny
    h = p.epsilon + s * s
    factors: list[Factor] = []
    boundary_factor(reading.boundary, p.collision_buffer, factors)
    beta_d, bx, by = product_with_gradient(factors)
    # H_d * beta_d plays the role of beta in phi = gamma / (gamma^alpha + beta)^(1/alpha).
    dbeta = (beta_d * 2.0 * s * nx + h * bx, beta_d * 2.0 * s * ny + h * by)
    return phi_and_gradient(gamma, (2.0 * ex, 2.0 * ey), h * beta_d, dbeta, p.alpha)


def consensus_phi(reading: SensorReading, p: RendezvousParams) -> tuple[float, float, float]:
    """phi_f and its gradient for a follower, over every sensed neighbour."""
    gamma = sx = sy = 0.0
    factors: list[Factor] = []
    for rx, ry in reading.neighbor_rel:
        gamma += rx * rx + ry * ry
        sx += rx
        sy += ry
        add_connectivity(rx, ry, p.sensing_radius, p.connectivity_buffer, factors)
    if not reading.neighbor_rel:
        return 0.0, 0.0, 0.0
    beta, bx, by = product_with_gradient(factors)
    return phi_and_gradient(gamma, (-2.0 * sx, -2.0 * sy), beta, (bx, by), p.alpha)


@dataclass
class HeadingMemory:
    """The one piece of state a robot carries: theta_d at its previous tick."""

    tick: int
    t: float
    theta_d: float


def desired_heading(gx: float, gy: float, heading: float) -> float:
    """theta_d = atan2(-dphi/dy, -dphi/dx), with atan2(0, 0) taken as the current heading."""
    if gx == 0.0 and gy == 0.0:
        return heading
    return math.atan2(-gy, -gx)


def rendezvous_control(
    reading: SensorReading, p: RendezvousParams, memory: HeadingMemory | None
) -> tuple[tuple[float, float], float, HeadingMemory]:
    """[v, w], phi_i and the memory for the next tick.

    d(theta_d)/dt is the backward difference against the previous tick; with no
    memory of the tick just before (first tick, restart, a missed tick) it is 0.
    In ``reverse`` mode the heading the robot tracks (theta_ref) is handed over
    from the flow line to its arrival heading as it arrives, and the rate is
    that of theta_ref.
    """
    phi, gx, gy = dipolar_phi(reading, p) if p.informed else consensus_phi(reading, p)
    theta = reading.heading
    theta_d = desired_heading(gx, gy, theta)
    direction = 1.0
    theta_ref = theta_d
    if p.heading_mode == "reverse":
        if _drive_backwards(reading, p, theta, theta_d):
            theta_d, direction = wrap_angle(theta_d + math.pi), -1.0
        theta_ref = _arrival_blend(reading, p, theta_d)
    if memory is not None and memory.tick == reading.tick - 1 and reading.t > memory.t:
        rate = wrap_angle(theta_ref - memory.theta_d) / (reading.t - memory.t)
    else:
        rate = 0.0
    g = math.sqrt(gx * gx + gy * gy)
    v = direction * p.gain_linear * g * math.cos(wrap_angle(theta - theta_d))
    w = -p.gain_angular * wrap_angle(theta - theta_ref) + rate
    return (v, w), phi, HeadingMemory(reading.tick, reading.t, theta_ref)


def _drive_backwards(
    reading: SensorReading, p: RendezvousParams, theta: float, theta_d: float
) -> bool:
    """Whether to follow the flow line in reverse (heading theta_d + pi, v < 0).

    The dipolar flow lines reach p* along the n_d axis from both sides; from the
    side where (p - p*) . n_d > 0 they arrive heading -n_d. Driving that half
    backwards makes the informed robot arrive facing n_d (Tanner and
    Kyriakopoulos). The flow lines never cross the surface (p - p*) . n_d = 0,
    so this choice does not chatter. Followers have no goal; they take whichever
    of the two headings is nearer, which saves turning.
    """
    if p.informed:
        assert reading.position is not None
        side = (reading.position[0] - p.goal[0]) * math.cos(p.goal_heading) + (
            reading.position[1] - p.goal[1]
        ) * math.sin(p.goal_heading)
        return side > 0.0
    return abs(wrap_angle(theta - theta_d)) > math.pi / 2


def _arrival_blend(reading: SensorReading, p: RendezvousParams, theta_d: float) -> float:
    """The heading to track: the flow line's far away, the arrival heading close in.

    Within about sqrt(eps) of p* the dipolar field is a round bowl, its flow
    lines radial, and at p* itself theta_d is undefined: tracking it there makes
    the heading chatter. So the informed robot hands over to theta* as
    |p - p*| falls below sqrt(eps)/2, and a follower to the circular mean of
    its neighbours' headings as its RMS distance to them falls below
    _FOLLOWER_ARRIVAL (heading consensus: the informed robot ignores its
    followers and holds theta*, so a connected group of followers ends there).
    """
    if p.informed:
        assert reading.position is not None
        dx = reading.position[0] - p.goal[0]
        dy = reading.position[1] - p.goal[1]
        distance = math.sqrt(dx * dx + dy * dy)
        scale, target = 0.5 * math.sqrt(p.epsilon), p.goal_heading
    else:
        rel = reading.neighbor_rel
        if not rel:
            return theta_d
        distance = math.sqrt(sum(x * x + y * y for x, y in rel) / len(rel))
        absolute = [reading.heading + h for h in reading.neighbor_heading]
        target = math.atan2(sum(map(math.sin, absolute)), sum(map(math.cos, absolute)))
        scale = _FOLLOWER_ARRIVAL
    weight = math.exp(-((distance / scale) ** 2))
    hx = (1.0 - weight) * math.cos(theta_d) + weight * math.cos(target)
    hy = (1.0 - weight) * math.sin(theta_d) + weight * math.sin(target)
    return theta_d if hx == 0.0 and hy == 0.0 else math.atan2(hy, hx)


# RMS distance to its neighbours below which a follower counts as arrived (m).
_FOLLOWER_ARRIVAL = 0.1
