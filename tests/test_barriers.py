"""b_ij and B_ik: the paper's piecewise values, continuity and C^1 at their borders."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tether_core.barriers import collision, connectivity, product_with_gradient

R, D2, D1 = 2.0, 0.4, 0.4


def b(d: float) -> float:
    return connectivity(d, R, D2)[0]


def db(d: float) -> float:
    return connectivity(d, R, D2)[1]


def B(d: float) -> float:
    return collision(d, D1)[0]


def dB(d: float) -> float:
    return collision(d, D1)[1]


def test_connectivity_pieces() -> None:
    assert b(0.0) == 1.0 and b(R - D2) == 1.0
    assert b(R) == 0.0 and b(R + 1.0) == 0.0
    # Midway through the escape region: s = 1.5 delta2 gives 0.75.
    assert b(R - D2 / 2) == pytest.approx(0.75)


def test_collision_pieces() -> None:
    assert B(0.0) == 0.0 and B(D1) == 1.0 and B(5.0) == 1.0
    assert B(D1 / 2) == pytest.approx(0.75)
    assert B(-0.1) == 0.0  # outside the workspace counts as touching the constraint


@pytest.mark.parametrize(
    ("f", "df", "border"),
    [(b, db, R - D2), (B, dB, D1)],
    ids=["b_ij at R-delta2", "B_ik at delta1"],
)
def test_c1_at_inner_borders(f, df, border) -> None:  # type: ignore[no-untyped-def]
    for h in (1e-4, 1e-6, 1e-8):
        assert f(border - h) == pytest.approx(f(border + h), abs=10 * h)
        assert df(border - h) == pytest.approx(df(border + h), abs=1e3 * h)
    assert df(border) == 0.0


def test_continuous_at_constraint_surfaces() -> None:
    for h in (1e-4, 1e-6, 1e-9):
        assert b(R - h) == pytest.approx(0.0, abs=10 * h / D2)
        assert B(h) == pytest.approx(0.0, abs=10 * h / D1)
    # The slope into the surface is the paper's -2/delta2 (b) and 2/delta1 (B).
    assert db(R - 1e-9) == pytest.approx(-2 / D2, rel=1e-6)
    assert dB(1e-9) == pytest.approx(2 / D1, rel=1e-6)


@given(st.floats(0.0, 3.0))
def test_range_and_slope_match_difference(d: float) -> None:
    assert 0.0 <= b(d) <= 1.0 and 0.0 <= B(d) <= 1.0
    h = 1e-7
    for f, df, kinks in ((b, db, (R,)), (B, dB, (0.0,))):
        if all(abs(d - k) > 2 * h for k in kinks) and d > 2 * h:
            assert df(d) == pytest.approx((f(d + h) - f(d - h)) / (2 * h), abs=1e-5)


@given(st.lists(st.floats(0.0, 1.0), min_size=0, max_size=6), st.integers(0, 5))
def test_product_gradient_with_zero_factors(values: list[float], zeros: int) -> None:
    rng = np.random.default_rng(len(values) + zeros)
    vals = np.array(values + [0.0] * min(zeros, 2))
    grads = rng.normal(size=(len(vals), 2))
    beta, gx, gy = product_with_gradient(
        [(float(v), float(g[0]), float(g[1])) for v, g in zip(vals, grads, strict=True)])
    dbeta = np.array([gx, gy])
    expected = np.zeros(2)
    for k in range(len(vals)):
        expected += grads[k] * np.prod(np.delete(vals, k))
    assert beta == pytest.approx(float(np.prod(vals)) if len(vals) else 1.0)
    np.testing.assert_allclose(dbeta, expected, atol=1e-12)
