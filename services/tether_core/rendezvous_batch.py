"""The rendezvous law for a batch of unicycles at once, equal bit for bit to
:func:`tether_core.rendezvous.rendezvous_control` agent by agent, tick after tick.

Vectorised over agents, never across them, with the techniques of
:mod:`tether_core.formation_batch`: each agent's operations run in the scalar
law's order (sums column by column; a follower's connectivity factors in its
neighbours' order, padded with exact (1, 0, 0); Python's float ``**`` for
powers). Beyond those:

* ``cos``, ``sin``, ``atan2`` and ``exp`` go through :mod:`math`, element by
  element, as in the scalar law: numpy's SIMD versions may round differently.
* ``sum()``, which the scalar law uses for a follower's arrival heading, is
  plain left-to-right addition up to Python 3.11 and Neumaier's compensated
  sum from 3.12; :func:`_py_sum` does whichever this interpreter's ``sum`` does.
* Where the scalar law raises (a ``math`` domain error, an overflowing ``**``,
  a division by a power that underflowed to 0), the batch raises too, so that
  a caller that then steps the agents one by one gets the same answers and errors.

The one piece of state, theta_ref of each agent's previous tick (the memory of
:class:`~tether_core.rendezvous.HeadingMemory`), is kept per row. A tick's
reading may hold any subset of the batch's agents (some got no reading): only
their memories advance, as only their scalar controllers would step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from tether_core.formation_batch import (
    _collision,
    _connectivity,
    _distance_factor,
    _padded,
    _product_with_gradient,
)
from tether_core.geometry import norms, wrap_angles
from tether_core.powers import power as _pow
from tether_core.reading import BatchReading
from tether_core.rendezvous import _FOLLOWER_ARRIVAL, HeadingMemory, RendezvousParams

# Whether this interpreter's sum() of floats is compensated (Neumaier, Python >= 3.12).
_COMPENSATED_SUM = sum([1.0, 1e100, 1.0, -1e100]) == 2.0


@dataclass
class RendezvousBatch:
    """The constants of a batch of robots (same task constants; each its own informed
    flag, goal and heading mode) and each robot's heading memory."""

    agents: np.ndarray  # (n,) scenario indices, ascending
    informed: np.ndarray  # (n,) bool
    goal: np.ndarray  # (n, 2); (0, 0) for followers
    goal_heading: np.ndarray  # (n,)
    normal: np.ndarray  # (n, 2): n_d = (cos, sin) of goal_heading, by math as the scalar law
    reverse: np.ndarray  # (n,) bool: heading_mode "reverse"
    alpha: float
    epsilon: float
    gain_linear: float
    gain_angular: float
    delta1: float  # collision buffer
    delta2: float  # connectivity buffer
    radius: float  # sensing radius
    # theta_ref of each robot's last tick, and that tick (HeadingMemory), by row
    has_memory: np.ndarray = field(init=False)
    memory_tick: np.ndarray = field(init=False)
    memory_t: np.ndarray = field(init=False)
    memory_theta: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = len(self.agents)
        self.has_memory = np.zeros(n, dtype=bool)
        self.memory_tick = np.zeros(n, dtype=np.int64)
        self.memory_t = np.zeros(n)
        self.memory_theta = np.zeros(n)

    @classmethod
    def build(cls, params: Sequence[RendezvousParams], agents: Sequence[int]) -> RendezvousBatch:
        """From each robot's own :class:`RendezvousParams` (``agents``: their scenario
        indices, ascending), with no memories yet (:meth:`remember` hands them over).

        Raises ValueError if the robots do not share the task's constants (alpha,
        epsilon, gains, buffers, sensing radius): the batch holds them once.
        """
        if not params:
            raise ValueError("a batch needs at least one robot")
        order = np.asarray(agents, dtype=np.intp)
        if len(order) != len(params) or np.any(np.diff(order) <= 0):
            raise ValueError("agents must be ascending, one per params")
        shared = {_shared(p) for p in params}
        if len(shared) != 1:
            raise ValueError("the robots of a batch must share the law's constants")
        alpha, epsilon, kv, kw, d1, d2, radius = shared.pop()
        for p in params:
            if p.heading_mode not in ("paper", "reverse"):
                raise ValueError(f"unknown heading_mode {p.heading_mode!r}")
        return cls(
            agents=order,
            informed=np.array([p.informed for p in params], dtype=bool),
            goal=np.array([p.goal for p in params], dtype=np.float64).reshape(-1, 2),
            goal_heading=np.array([p.goal_heading for p in params], dtype=np.float64),
            normal=np.array([(math.cos(p.goal_heading), math.sin(p.goal_heading))
                             for p in params], dtype=np.float64).reshape(-1, 2),
            reverse=np.array([p.heading_mode == "reverse" for p in params], dtype=bool),
            alpha=alpha, epsilon=epsilon, gain_linear=kv, gain_angular=kw,
            delta1=d1, delta2=d2, radius=radius)

    # -- the memory of one robot, for handing it over to (and back from) its scalar law --

    def _row(self, agent: int) -> int:
        r = int(np.searchsorted(self.agents, agent))
        if r == len(self.agents) or self.agents[r] != agent:
            raise KeyError(f"agent {agent} is not in this batch")
        return r

    def memory(self, agent: int) -> HeadingMemory | None:
        """Agent ``agent``'s memory, as its :class:`RendezvousController` would hold it."""
        r = self._row(agent)
        if not self.has_memory[r]:
            return None
        return HeadingMemory(int(self.memory_tick[r]), float(self.memory_t[r]),
                             float(self.memory_theta[r]))

    def remember(self, agent: int, memory: HeadingMemory | None) -> None:
        """Set agent ``agent``'s memory (from its scalar controller)."""
        r = self._row(agent)
        self.has_memory[r] = memory is not None
        if memory is not None:
            self.memory_tick[r] = memory.tick
            self.memory_t[r] = memory.t
            self.memory_theta[r] = memory.theta_d

    # -- the law ----------------------------------------------------------------------------

    def rows_of(self, b: BatchReading) -> np.ndarray | slice:
        """Which of the batch's rows ``b``'s agents are (all of them, or a subset)."""
        if np.array_equal(b.agents, self.agents):
            return slice(None)
        rows = np.searchsorted(self.agents, b.agents)
        if np.any(rows >= len(self.agents)) or not np.array_equal(
                self.agents[np.minimum(rows, len(self.agents) - 1)], b.agents):
            raise KeyError("the reading holds agents this batch does not know")
        return rows

    def control(self, b: BatchReading) -> tuple[np.ndarray, np.ndarray]:
        """(controls [v, w] (n, 2), phi (n,)) for ``b``'s readings (the batch's agents or
        any subset, ascending), and each of those robots' memory for its next tick."""
        rows = self.rows_of(b)
        n = b.n
        informed = self.informed[rows]
        if np.any(informed & ~b.informed):
            raise ValueError("an informed robot's reading must carry its own position")
        theta = b.heading
        phi, gx, gy = np.zeros(n), np.zeros(n), np.zeros(n)
        inf = np.flatnonzero(informed)
        fol = np.flatnonzero(~informed)
        # the informed robots' dipolar function; its (p - p*) . n_d and |p - p*|^2
        goal = self.goal[rows][inf]
        normal = self.normal[rows][inf]
        ex = b.position[inf, 0] - goal[:, 0]
        ey = b.position[inf, 1] - goal[:, 1]
        gamma_d = ex * ex + ey * ey
        side = ex * normal[:, 0] + ey * normal[:, 1]
        phi[inf], gx[inf], gy[inf] = self._dipolar(b.boundary[inf], gamma_d, ex, ey, side,
                                                   normal)
        # the followers' consensus function, over their neighbours in the padded layout
        nb = _Neighbours(b, fol)
        phi[fol], gx[fol], gy[fol] = self._consensus(nb)

        theta_d = _desired_heading(gx, gy, theta)
        direction = np.ones(n)
        theta_ref = theta_d
        rev = self.reverse[rows]
        if rev.any():
            back = np.zeros(n, dtype=bool)
            back[inf] = side > 0.0
            back[fol] = np.abs(wrap_angles(theta[fol] - theta_d[fol])) > math.pi / 2
            back &= rev
            theta_d = np.where(back, wrap_angles(theta_d + math.pi), theta_d)
            direction = np.where(back, -1.0, 1.0)
            theta_ref = theta_d.copy()
            r_inf, r_fol = rev[inf], rev[fol]
            theta_ref[inf[r_inf]] = self._blend(
                theta_d[inf[r_inf]], np.sqrt(gamma_d[r_inf]), 0.5 * math.sqrt(self.epsilon),
                normal[r_inf, 0], normal[r_inf, 1])
            blended = r_fol & (nb.count > 0)
            if blended.any():
                distance, cos_t, sin_t = _follower_target(nb, theta[fol], blended)
                at = fol[blended]
                theta_ref[at] = self._blend(theta_d[at], distance, _FOLLOWER_ARRIVAL,
                                            cos_t, sin_t)

        rate = np.zeros(n)
        tick, t = b.tick, b.t
        fresh = (self.has_memory[rows] & (self.memory_tick[rows] == tick - 1)
                 & (t > self.memory_t[rows]))
        if fresh.any():
            since = self.memory_theta[rows][fresh]
            rate[fresh] = wrap_angles(theta_ref[fresh] - since) / (t - self.memory_t[rows][fresh])
        g = np.sqrt(gx * gx + gy * gy)
        v = direction * self.gain_linear * g * _map(math.cos, wrap_angles(theta - theta_d))
        w = -self.gain_angular * wrap_angles(theta - theta_ref) + rate
        control = np.stack([v, w], axis=1)
        # the memories, last: an exception above leaves every robot's as it was
        self.has_memory[rows] = True
        self.memory_tick[rows] = tick
        self.memory_t[rows] = t
        self.memory_theta[rows] = theta_ref
        return control, phi

    def _dipolar(self, boundary: np.ndarray, gamma: np.ndarray, ex: np.ndarray,
                 ey: np.ndarray, s: np.ndarray, normal: np.ndarray,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rendezvous.dipolar_phi, row by row: beta_d is B_i0 alone."""
        h = self.epsilon + s * s
        d0 = norms(boundary)
        m = len(d0)
        value, fx, fy = np.ones((m, 1)), np.zeros((m, 1)), np.zeros((m, 1))
        on = np.flatnonzero(d0 < self.delta1)
        if len(on):
            v, vx, vy = _distance_factor(*_collision(d0[on], self.delta1), boundary[on], d0[on])
            value[on, 0], fx[on, 0], fy[on, 0] = v, vx, vy
        beta_d, bx, by = _product_with_gradient(value, fx, fy)
        nx, ny = normal[:, 0], normal[:, 1]
        dbx = beta_d * 2.0 * s * nx + h * bx
        dby = beta_d * 2.0 * s * ny + h * by
        return _phi_and_gradient(gamma, 2.0 * ex, 2.0 * ey, h * beta_d, dbx, dby, self.alpha)

    def _consensus(self, nb: _Neighbours) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rendezvous.consensus_phi, row by row (0, 0, 0 for a robot that sees no one)."""
        m = len(nb.count)
        gamma, sx, sy = np.zeros(m), np.zeros(m), np.zeros(m)
        for c in range(nb.width):  # padding adds +0.0 to sums that are never -0.0
            rx, ry = nb.rx[:, c], nb.ry[:, c]
            gamma = gamma + (rx * rx + ry * ry)
            sx = sx + rx
            sy = sy + ry
        value, fx, fy = self._connectivity_factors(nb)
        beta, bx, by = _product_with_gradient(value, fx, fy)
        phi, gx, gy = _phi_and_gradient(gamma, -2.0 * sx, -2.0 * sy, beta, bx, by, self.alpha)
        seen = nb.count > 0
        return (np.where(seen, phi, 0.0), np.where(seen, gx, 0.0), np.where(seen, gy, 0.0))

    def _connectivity_factors(self, nb: _Neighbours,
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m, W) columns of each robot's b_ij < 1, in its neighbours' order, padded (1, 0, 0)."""
        m = len(nb.count)
        row, col = np.nonzero(nb.mask)  # row-major: each robot's neighbours in order
        vec = np.stack([nb.rx[row, col], nb.ry[row, col]], axis=1)
        d = norms(vec)
        near = np.flatnonzero(d > self.radius - self.delta2)  # b_ij < 1 only out here
        b, slope = _connectivity(d[near], self.radius, self.delta2)
        keep = near[b < 1.0]
        v, vx, vy = _distance_factor(b[b < 1.0], slope[b < 1.0], vec[keep], d[keep])
        return _padded(row[keep], m, v, vx, vy)

    @staticmethod
    def _blend(theta_d: np.ndarray, distance: np.ndarray, scale: float,
               cos_target: np.ndarray, sin_target: np.ndarray) -> np.ndarray:
        """rendezvous._arrival_blend's hand-over from theta_d to the target heading."""
        weight = _map(math.exp, -_pow(distance / scale, 2))
        hx = (1.0 - weight) * _map(math.cos, theta_d) + weight * cos_target
        hy = (1.0 - weight) * _map(math.sin, theta_d) + weight * sin_target
        zero = (hx == 0.0) & (hy == 0.0)
        return np.where(zero, theta_d, _map(math.atan2, hy, hx))


def _shared(p: RendezvousParams) -> tuple[float, ...]:
    return (p.alpha, p.epsilon, p.gain_linear, p.gain_angular, p.collision_buffer,
            p.connectivity_buffer, p.sensing_radius)


class _Neighbours:
    """The neighbours of rows ``rows`` of a batch, padded to (m, W) (0 where none)."""

    def __init__(self, b: BatchReading, rows: np.ndarray) -> None:
        starts = b.starts[rows]
        self.count = b.starts[rows + 1] - starts
        self.width = int(self.count.max(initial=0))
        cols = np.arange(self.width)
        self.mask = cols[None, :] < self.count[:, None]
        self.index = np.where(self.mask, starts[:, None] + cols[None, :], 0)
        m = len(rows)
        if self.width:
            self.rx = np.where(self.mask, b.neighbor_rel[self.index, 0], 0.0)
            self.ry = np.where(self.mask, b.neighbor_rel[self.index, 1], 0.0)
            self.heading = np.where(self.mask, b.neighbor_heading[self.index], 0.0)
        else:
            self.rx = self.ry = self.heading = np.zeros((m, 0))


def _follower_target(nb: _Neighbours, theta: np.ndarray, rows: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For followers ``rows`` (each with a neighbour): the RMS distance to the neighbours
    and (cos, sin) of the circular mean of their absolute headings (the scalar law's
    sum() over them, then atan2)."""
    mask = nb.mask[rows]
    rx, ry, rel_heading = nb.rx[rows], nb.ry[rows], nb.heading[rows]
    count = nb.count[rows]
    distance = np.sqrt(_py_sum(rx * rx + ry * ry, mask) / count)
    absolute = theta[rows][:, None] + rel_heading
    at = mask.ravel()
    sines, cosines = np.zeros(mask.shape), np.zeros(mask.shape)
    sines.ravel()[at] = _map(math.sin, absolute.ravel()[at])
    cosines.ravel()[at] = _map(math.cos, absolute.ravel()[at])
    target = _map(math.atan2, _py_sum(sines, mask), _py_sum(cosines, mask))
    return distance, _map(math.cos, target), _map(math.sin, target)


def _py_sum(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Python's ``sum()`` of each row's masked floats (at least one per row), left to right."""
    total = np.zeros(len(x))
    if not _COMPENSATED_SUM:
        for c in range(x.shape[1]):
            total = np.where(mask[:, c], total + x[:, c], total)
        return total
    comp = np.zeros(len(x))  # CPython's Neumaier sum (bltinmodule.c, builtin_sum_impl)
    for c in range(x.shape[1]):
        v = x[:, c]
        t = total + v
        step = np.where(np.abs(total) >= np.abs(v), (total - t) + v, (v - t) + total)
        comp = np.where(mask[:, c], comp + step, comp)
        total = np.where(mask[:, c], t, total)
    use = (comp != 0.0) & np.isfinite(comp)
    return np.where(use, total + comp, total)


def _desired_heading(gx: np.ndarray, gy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """rendezvous.desired_heading: atan2(-dphi/dy, -dphi/dx), the heading where both are 0."""
    zero = (gx == 0.0) & (gy == 0.0)
    out = heading.copy()
    go = np.flatnonzero(~zero)
    out[go] = _map(math.atan2, -gy[go], -gx[go])
    return out


def _map(f: Callable[..., float], *args: np.ndarray) -> np.ndarray:
    """``f`` of :mod:`math` element by element, on Python floats (raises as it does)."""
    return np.fromiter(map(f, *(a.tolist() for a in args)), dtype=np.float64,
                       count=len(args[0]))


def _phi_and_gradient(gamma: np.ndarray, dgx: np.ndarray, dgy: np.ndarray, beta: np.ndarray,
                      dbx: np.ndarray, dby: np.ndarray, alpha: float,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """navigation.phi_and_gradient, element by element (phi 1, gradient 0 where S <= 0);
    raises ZeroDivisionError where the scalar law would divide by a power that is 0."""
    s = _pow(gamma, alpha) + beta
    ok = s > 0.0
    safe = np.where(ok, s, 1.0)
    root = _pow(safe, 1.0 / alpha)
    scale = _pow(safe, 1.0 + 1.0 / alpha)
    if np.any(ok & ((root == 0.0) & (beta != 0.0) | (scale == 0.0))):
        raise ZeroDivisionError("float division by zero")
    phi = np.where(beta == 0.0, 1.0, np.minimum(gamma / np.where(root == 0.0, 1.0, root), 1.0))
    safe_scale = np.where(scale == 0.0, 1.0, scale)
    k = gamma / alpha
    gx = (beta * dgx - k * dbx) / safe_scale
    gy = (beta * dgy - k * dby) / safe_scale
    return np.where(ok, phi, 1.0), np.where(ok, gx, 0.0), np.where(ok, gy, 0.0)
