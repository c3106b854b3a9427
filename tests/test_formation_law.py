"""The formation law: analytic gradient against finite differences, range, constraint values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from lawkit import central_difference, reading_for
from tether_core.formation import FormationParams, formation_control, formation_phi

RS, D1, D2, RW = 2.0, 0.4, 0.4, 10.0
# Distances that put a neighbour on, or just beside, every border of b_ij and B_ik.
BORDERS = [D1, RS - D2, RS]


def params(offsets: dict[str, tuple[float, float]], alpha: float = 1.5) -> FormationParams:
    return FormationParams(offsets, alpha, 1.0, D1, D2, RS)


@st.composite
def distances(draw: st.DrawFn) -> float:
    """Mostly uniform, often within 1e-2 of a region border (but clear of the FD step)."""
    if draw(st.booleans()):
        return draw(st.floats(0.05, 1.99))
    border = draw(st.sampled_from(BORDERS))
    offset = draw(st.floats(1e-4, 1e-2)) * draw(st.sampled_from([-1.0, 1.0]))
    return border + offset


@st.composite
def worlds(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, float]:
    n = draw(st.integers(1, 5))
    me = np.array([draw(st.floats(-9.5, 9.5)), draw(st.floats(-9.5, 9.5))])
    assume(np.hypot(*me) < RW - 0.01)
    others = []
    for _ in range(n):
        d, a = draw(distances()), draw(st.floats(-np.pi, np.pi))
        others.append(me + d * np.array([np.cos(a), np.sin(a)]))
    obstacles = []
    for _ in range(draw(st.integers(0, 3))):
        d, a = draw(distances()), draw(st.floats(-np.pi, np.pi))
        obstacles.append(me + d * np.array([np.cos(a), np.sin(a)]))
    m = draw(st.integers(1, n))
    offsets = {
        f"a{k + 1}": (draw(st.floats(-1.5, 1.5)), draw(st.floats(-1.5, 1.5))) for k in range(m)
    }
    alpha = draw(st.sampled_from([1.0, 1.2, 1.5, 2.0, 3.0]))
    return me, np.array(others), np.array(obstacles).reshape(-1, 2), offsets, alpha


def phi_at(x: np.ndarray, others: np.ndarray, obstacles: np.ndarray, p: FormationParams) -> float:
    return formation_phi(reading_for(x, others, obstacles, workspace_radius=RW), p)[0]


@given(worlds())
def test_gradient_matches_finite_differences(world) -> None:  # type: ignore[no-untyped-def]
    me, others, obstacles, offsets, alpha = world
    p = params(offsets, alpha)
    dists = np.hypot(*(others - me).T)
    # A formation neighbour at or past R_s makes phi = 1 flat; the kink at R_s itself
    # (slope -2/delta2 on one side, 0 on the other) has no derivative to compare.
    assume(np.all(np.abs(dists - RS) > 1e-5))
    _, gx, gy = formation_phi(reading_for(me, others, obstacles, workspace_radius=RW), p)
    grad = np.array([gx, gy])
    fd = central_difference(lambda x: phi_at(x, others, obstacles, p), me)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)


@given(worlds())
def test_phi_in_unit_interval(world) -> None:  # type: ignore[no-untyped-def]
    me, others, obstacles, offsets, alpha = world
    phi = phi_at(me, others, obstacles, params(offsets, alpha))
    assert 0.0 <= phi <= 1.0


def test_phi_zero_at_the_formation() -> None:
    me = np.array([0.0, 0.0])
    others = np.array([[1.0, 0.0], [0.0, 1.0]])
    # c_ij = q_i - q_j at the formation
    p = params({"a1": (-1.0, 0.0), "a2": (0.0, -1.0)})
    phi, gx, gy = formation_phi(reading_for(me, others), p)
    assert phi == 0.0
    assert (gx, gy) == (0.0, 0.0)


@pytest.mark.parametrize(
    "case",
    ["neighbour at R_c", "neighbour unseen", "agent on an obstacle", "agent touches an agent",
     "agent on the boundary"],
)
def test_phi_is_one_where_a_constraint_is_touched(case: str) -> None:
    me = np.array([0.0, 0.0])
    others = np.array([[1.0, 0.0]])
    obstacles = None
    rw = RW
    if case == "neighbour at R_c":
        others = np.array([[RS, 0.0]])
    elif case == "neighbour unseen":
        others = np.array([[RS + 0.5, 0.0]])
    elif case == "agent on an obstacle":
        obstacles = np.array([[0.0, 0.0]])
    elif case == "agent touches an agent":
        others = np.array([[1.0, 0.0], [0.0, 0.0]])
    else:
        me = np.array([RW, 0.0])
        others = me + np.array([[-1.0, 0.0]])
    p = params({"a1": (0.5, 0.5)})
    phi = formation_phi(reading_for(me, others, obstacles, workspace_radius=rw), p)[0]
    assert phi == 1.0
    u, _ = formation_control(reading_for(me, others, obstacles, workspace_radius=rw), p)
    assert np.all(np.isfinite(u))


def test_control_descends_phi() -> None:
    me = np.array([0.3, -0.2])
    others = np.array([[1.0, 0.4], [-0.5, 1.1]])
    p = params({"a1": (-1.0, 0.0), "a2": (0.5, -1.0)})
    r = reading_for(me, others)
    u, phi = formation_control(r, p)
    after = formation_phi(reading_for(me + 1e-3 * np.array(u), others), p)[0]
    assert after < phi
