"""The sensor model: only local information, inclusion exactly at R_s, boundary vector."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tether_core.sensing import SensorModel


def model(n: int, informed: tuple[bool, ...] | None = None, obstacles=None) -> SensorModel:  # type: ignore[no-untyped-def]
    return SensorModel(
        agent_ids=tuple(f"a{k}" for k in range(n)),
        workspace_radius=10.0,
        sensing_radius=2.0,
        obstacles=np.zeros((0, 2)) if obstacles is None else np.array(obstacles, float),
        informed=informed or (False,) * n,
    )


def test_neighbours_within_radius_in_agent_order() -> None:
    pose = np.array([[0, 0, 0], [3, 0, 0], [1.5, 0, 0], [0, -1, 0]], dtype=float)
    r = model(4).read(7, 0.7, pose)
    assert r[0].neighbor_ids == ("a2", "a3")
    np.testing.assert_array_equal(r[0].neighbor_rel, [[1.5, 0.0], [0.0, -1.0]])
    assert r[1].neighbor_ids == ("a2",)
    assert r[0].tick == 7 and r[0].t == 0.7


def test_inclusion_is_inclusive_at_the_sensing_radius() -> None:
    pose = np.array([[0, 0, 0], [2.0, 0, 0], [0, 2.0 + 1e-12, 0]], dtype=float)
    r = model(3).read(0, 0.0, pose)
    assert r[0].neighbor_ids == ("a1",)


def test_relative_headings_and_compass() -> None:
    pose = np.array([[0, 0, 3.0], [1, 0, -3.0]], dtype=float)
    r = model(2).read(0, 0.0, pose)
    assert r[0].heading == 3.0
    assert r[0].neighbor_heading[0] == pytest.approx(2 * math.pi - 6.0)


def test_only_informed_agents_know_their_position() -> None:
    pose = np.array([[1, 2, 0], [1.5, 2, 0]], dtype=float)
    r = model(2, informed=(True, False)).read(0, 0.0, pose)
    np.testing.assert_array_equal(r[0].position, [1.0, 2.0])
    assert r[1].position is None


def test_obstacles_within_radius_only() -> None:
    pose = np.array([[0, 0, 0]], dtype=float)
    r = model(1, obstacles=[[1.0, 1.0], [5.0, 0.0], [0.0, -2.0]]).read(0, 0.0, pose)
    np.testing.assert_array_equal(r[0].obstacle_rel, [[1.0, 1.0], [0.0, -2.0]])


def test_boundary_vector_points_to_the_nearest_boundary_point() -> None:
    pose = np.array([[3.0, 4.0, 0], [0.0, 0.0, 0]], dtype=float)
    r = model(2).read(0, 0.0, pose)
    np.testing.assert_allclose(r[0].boundary, [3.0, 4.0])  # (6, 8) - (3, 4)
    np.testing.assert_array_equal(r[1].boundary, [10.0, 0.0])  # the centre: +x by convention


def test_readings_scale_to_many_agents() -> None:
    rng = np.random.default_rng(0)
    pose = np.zeros((2000, 3))
    pose[:, :2] = rng.uniform(-9, 9, size=(2000, 2)) / 1.5
    readings = model(2000).read(0, 0.0, pose)
    k = 123
    d = np.hypot(*(pose[:, :2] - pose[k, :2]).T)
    expected = tuple(f"a{j}" for j in np.flatnonzero(d <= 2.0) if j != k)
    assert readings[k].neighbor_ids == expected


def test_tree_and_all_pairs_give_the_same_readings(monkeypatch: pytest.MonkeyPatch) -> None:
    """Both ways of finding neighbours and obstacles (all pairs for small scenes, k-d
    trees for large ones) give the same readings, bit for bit, also with an agent
    exactly on an obstacle and pairs exactly at R_s."""
    from tether_core import sensing

    rng = np.random.default_rng(3)
    pose = np.zeros((400, 3))
    pose[:, :2] = rng.uniform(-9, 9, size=(400, 2)) / 1.3
    pose[1, :2] = pose[0, :2] + (2.0, 0.0)  # exactly at the sensing radius
    obstacles = rng.uniform(-7, 7, size=(300, 2))
    obstacles[0] = pose[5, :2]  # an agent on an obstacle
    tree = model(400, obstacles=obstacles)  # > 64 obstacles: the obstacle tree
    by_tree = tree.read_batch(0, 0.0, pose)
    monkeypatch.setattr(sensing, "DENSE_MAX", 10**6)
    dense = model(400, obstacles=obstacles)  # all agent pairs, all agent-obstacle pairs
    by_pairs = dense.read_batch(0, 0.0, pose)
    assert tree._obstacle_tree is not None and dense._obstacle_tree is None
    for name in ("starts", "neighbor", "neighbor_rel", "obstacle_starts", "obstacle_rel"):
        assert getattr(by_tree, name).tobytes() == getattr(by_pairs, name).tobytes(), name
    assert 1 in by_tree.neighbor[by_tree.starts[0]:by_tree.starts[1]]
