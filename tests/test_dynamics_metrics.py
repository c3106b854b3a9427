"""Integrator, metrics and the world's edge-break events."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tether_core.dynamics import euler_step
from tether_core.geometry import wrap_angle, wrap_angles
from tether_core.graph import fiedler_value, is_connected
from tether_core.metrics import convergence_time
from tether_core.sensing import SensorModel


def test_single_integrator_step() -> None:
    pose = np.array([[1.0, 2.0, 0.0]])
    nxt = euler_step(pose, np.array([[0.5, -1.0]]), np.array([False]), 0.1)
    np.testing.assert_array_equal(nxt, [[1.05, 1.9, 0.0]])


def test_unicycle_step_and_heading_wrap() -> None:
    pose = np.array([[0.0, 0.0, math.pi - 0.01]])
    nxt = euler_step(pose, np.array([[1.0, 1.0]]), np.array([True]), 0.1)
    assert nxt[0, 0] == pytest.approx(0.1 * math.cos(math.pi - 0.01))
    assert nxt[0, 1] == pytest.approx(0.1 * math.sin(math.pi - 0.01))
    assert nxt[0, 2] == pytest.approx(-math.pi + 0.09)


def test_wrap_is_half_open_at_minus_pi() -> None:
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi
    a = np.linspace(-20, 20, 1001)
    np.testing.assert_array_equal(wrap_angles(a), [wrap_angle(x) for x in a])


def pairs_of(points: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    m = SensorModel(tuple(f"a{k}" for k in range(len(points))), 10.0, 2.0,
                    np.zeros((0, 2)), (False,) * len(points))
    return m.neighbor_pairs(np.array(points, dtype=float))


def test_fiedler_of_a_path() -> None:
    pi, pj = pairs_of([(0, 0), (1.5, 0), (3, 0), (4.5, 0)])
    # Path graph P4: lambda_2 = 2 - 2 cos(pi / 4)
    assert fiedler_value(4, pi, pj) == pytest.approx(2 - 2 * math.cos(math.pi / 4))
    assert is_connected(4, pi, pj)


def test_disconnected_graph() -> None:
    pi, pj = pairs_of([(0, 0), (1.5, 0), (5, 0)])
    assert not is_connected(3, pi, pj)
    assert fiedler_value(3, pi, pj) == pytest.approx(0.0, abs=1e-12)


def test_convergence_time() -> None:
    t = np.arange(5) * 0.5
    assert convergence_time(t, np.array([3, 2, 0.5, 0.1, 0.05]), 1.0) == 1.0
    assert convergence_time(t, np.array([3, 0.1, 2, 0.1, 0.05]), 1.0) == 1.5
    assert convergence_time(t, np.array([3, 2, 2, 2, 2.0]), 1.0) is None


def test_sparse_fiedler_matches_dense() -> None:
    rng = np.random.default_rng(3)
    n = 600
    positions = rng.uniform(-12.0, 12.0, size=(n, 2))
    model = SensorModel(tuple(f"a{k}" for k in range(n)), 100.0, 2.5, np.zeros((0, 2)),
                        (False,) * n)
    pi, pj = model.neighbor_pairs(positions)
    lap = np.zeros((n, n))
    lap[pi, pj] = -1.0
    lap[np.arange(n), np.arange(n)] = -lap.sum(axis=1)
    dense = float(np.linalg.eigvalsh(lap)[1])
    if is_connected(n, pi, pj):
        assert fiedler_value(n, pi, pj) == pytest.approx(dense, rel=1e-8)
    else:
        assert fiedler_value(n, pi, pj) == 0.0 and dense == pytest.approx(0.0, abs=1e-9)
