"""The rendezvous laws: dipolar and consensus gradients, theta_d, v and w."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from lawkit import central_difference, reading_for
from tether_core.rendezvous import (
    HeadingMemory,
    RendezvousParams,
    consensus_phi,
    desired_heading,
    dipolar_phi,
    rendezvous_control,
)

RS, D1, D2, RW = 2.0, 0.4, 0.4, 5.0


def params(informed: bool, mode: str = "paper", alpha: float = 1.2, heading: float = 0.0):  # type: ignore[no-untyped-def]
    return RendezvousParams(informed, (0.3, -0.2), heading, alpha, 0.05, 1.0, 2.0, D1, D2, RS, mode)


@given(
    st.floats(-4.99, 4.99), st.floats(-4.99, 4.99), st.sampled_from([1.0, 1.2, 2.0]),
    st.floats(-math.pi, math.pi),
)
def test_dipolar_gradient(x: float, y: float, alpha: float, goal_heading: float) -> None:
    me = np.array([x, y])
    r = math.hypot(x, y)
    assume(r < RW - 1e-4 and abs(r - (RW - D1)) > 1e-5)
    p = params(True, alpha=alpha, heading=goal_heading)

    def alone(q: np.ndarray):  # type: ignore[no-untyped-def]
        return reading_for(q, np.zeros((0, 2)), workspace_radius=RW, informed=True)

    def phi(q: np.ndarray) -> float:
        return dipolar_phi(alone(q), p)[0]

    value, gx, gy = dipolar_phi(alone(me), p)
    grad = np.array([gx, gy])
    assert 0.0 <= value <= 1.0
    np.testing.assert_allclose(grad, central_difference(phi, me), rtol=1e-4, atol=1e-6)


def test_dipolar_phi_at_goal_and_boundary() -> None:
    p = params(True)
    at_goal = reading_for(np.array(p.goal), np.zeros((0, 2)), workspace_radius=RW, informed=True)
    assert dipolar_phi(at_goal, p)[0] == 0.0
    on_edge = reading_for(np.array([RW, 0.0]), np.zeros((0, 2)), workspace_radius=RW, informed=True)
    assert dipolar_phi(on_edge, p)[0] == 1.0


@st.composite
def follower_worlds(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    me = np.array([draw(st.floats(-2, 2)), draw(st.floats(-2, 2))])
    others = []
    for _ in range(draw(st.integers(1, 5))):
        if draw(st.booleans()):
            d = draw(st.floats(0.0, 1.99))
        else:
            d = draw(st.sampled_from([RS - D2, RS])) + draw(st.floats(1e-4, 1e-2)) * draw(
                st.sampled_from([-1.0, 1.0])
            )
        a = draw(st.floats(-math.pi, math.pi))
        others.append(me + d * np.array([math.cos(a), math.sin(a)]))
    return me, np.array(others)


@given(follower_worlds(), st.sampled_from([1.0, 1.2, 2.0]))
def test_consensus_gradient(world, alpha: float) -> None:  # type: ignore[no-untyped-def]
    me, others = world
    assume(np.all(np.abs(np.hypot(*(others - me).T) - RS) > 1e-5))
    p = params(False, alpha=alpha)

    def phi(q: np.ndarray) -> float:
        return consensus_phi(reading_for(q, others, workspace_radius=RW), p)[0]

    value, gx, gy = consensus_phi(reading_for(me, others, workspace_radius=RW), p)
    grad = np.array([gx, gy])
    assert 0.0 <= value <= 1.0
    np.testing.assert_allclose(grad, central_difference(phi, me), rtol=1e-4, atol=1e-6)


def test_consensus_phi_is_one_at_the_sensing_radius() -> None:
    p = params(False)
    r = reading_for(np.zeros(2), np.array([[RS, 0.0], [0.5, 0.0]]), workspace_radius=RW)
    assert consensus_phi(r, p)[0] == 1.0


def test_atan2_zero_zero_is_current_heading() -> None:
    assert desired_heading(0.0, 0.0, 1.25) == 1.25
    assert desired_heading(-1.0, 0.0, 3.0) == 0.0
    assert desired_heading(0.0, -2.0, 0.0) == pytest.approx(math.pi / 2)


def test_lone_follower_holds_still() -> None:
    r = reading_for(np.zeros(2), np.zeros((0, 2)), workspace_radius=RW, heading=0.7)
    control, phi, memory = rendezvous_control(r, params(False), None)
    assert control == (0.0, 0.0)
    assert phi == 0.0 and memory.theta_d == 0.7


def test_v_and_w_follow_the_paper() -> None:
    p = params(True)
    me = np.array([2.0, 1.0])
    r = reading_for(me, np.zeros((0, 2)), workspace_radius=RW, heading=0.4, informed=True)
    _, gx, gy = dipolar_phi(r, p)
    grad = np.array([gx, gy])
    theta_d = math.atan2(-gy, -gx)
    control, _, memory = rendezvous_control(r, p, None)
    err = 0.4 - theta_d
    assert control[0] == pytest.approx(p.gain_linear * np.linalg.norm(grad) * math.cos(err))
    assert control[1] == pytest.approx(-p.gain_angular * err)  # no memory: d(theta_d)/dt = 0
    # With memory of the tick before, the backward difference is added.
    r1 = reading_for(me, np.zeros((0, 2)), workspace_radius=RW, heading=0.4, informed=True, tick=1)
    prior = HeadingMemory(tick=0, t=0.0, theta_d=theta_d - 0.05)
    control1, _, _ = rendezvous_control(r1, p, prior)
    assert control1[1] == pytest.approx(-p.gain_angular * err + 0.05 / 0.1)
    # A memory that is not of the tick just before is ignored (restart, missed tick).
    stale = HeadingMemory(tick=-5, t=-0.5, theta_d=0.0)
    assert rendezvous_control(r1, p, stale)[0][1] == pytest.approx(-p.gain_angular * err)
    assert memory.tick == 0


def test_heading_error_is_wrapped() -> None:
    # theta = 3.0 and theta_d near -3.0 differ by 0.28 rad across pi, not 6.0 rad.
    p = params(False)
    me = np.zeros(2)
    other = np.array([[-1.0, -0.142]])  # theta_d = atan2(-0.142, -1) ~ -3.0
    r = reading_for(me, other, workspace_radius=RW, heading=3.0)
    control, _, _ = rendezvous_control(r, p, None)
    assert abs(control[1]) < 2.0 * 0.5


def test_reverse_mode_drives_backwards_on_the_far_side() -> None:
    p = params(True, mode="reverse")
    me = np.array([2.0, 0.3])  # (p - p*) . n_d > 0 with theta* = 0
    r = reading_for(me, np.zeros((0, 2)), workspace_radius=RW, heading=0.0, informed=True)
    control, _, memory = rendezvous_control(r, p, None)
    assert control[0] < 0.0  # backwards, facing n_d
    assert abs(memory.theta_d) < math.pi / 2
