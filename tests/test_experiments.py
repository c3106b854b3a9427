"""experiments/expkit.py: the initial-graph centralities that experiment 3 picks by."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
from expkit import adjacency, argmax_lowest, centralities, wilson


def test_path_graph() -> None:
    # 0 - 1 - 2 - 3 - 4, 1 m apart, radius 1.5: the middle robot is the most central.
    xy = np.array([[float(i), 0.0] for i in range(5)])
    c = centralities(adjacency(xy, 1.5))
    assert c["degree"].tolist() == [1, 2, 2, 2, 1]
    assert np.allclose(c["closeness"], [4 / 10, 4 / 7, 4 / 6, 4 / 7, 4 / 10])
    assert argmax_lowest(c["closeness"]) == 2 and argmax_lowest(c["eigenvector"]) == 2
    assert argmax_lowest(c["degree"]) == 1  # ties: the lowest index
    assert (c["eigenvector"] > 0).all()


def test_star_and_disconnected() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [9.0, 9.0]])
    c = centralities(adjacency(xy, 1.2))
    assert c["degree"].tolist() == [3, 1, 1, 1, 0]
    assert c["closeness"][4] == 0.0 and argmax_lowest(c["closeness"]) == 0
    assert argmax_lowest(c["eigenvector"]) == 0


def test_wilson() -> None:
    lo, hi = wilson(10, 10)
    assert abs(hi - 1.0) < 1e-12 and abs(lo - 0.722) < 1e-3
    lo, hi = wilson(0, 20)
    assert lo == 0.0 and abs(hi - 0.161) < 1e-3
