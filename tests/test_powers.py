"""tether_core.powers: numpy's power only where it gives C pow's bits (the scalar laws'
``**``), the element-wise loop elsewhere, and the same exceptions."""

from __future__ import annotations

import numpy as np
import pytest

from tether_core import powers


@pytest.mark.parametrize("y", [1.5, 1 / 1.5, 1 + 1 / 1.5, 1.2, 1 / 1.2, 2.0, 0.5, 3.0, 0.1])
def test_every_exponent_gives_pows_bits(y: float) -> None:
    rng = np.random.default_rng(7)
    x = np.concatenate([np.exp(rng.uniform(-40, 40, 20000)), [0.0, 1.0]])
    assert powers.power(x, y).tobytes() == np.array([v**y for v in x.tolist()]).tobytes()


def test_exponents_numpy_computes_otherwise_take_the_loop() -> None:
    assert not powers._numpy_agrees(2.0) and not powers._numpy_agrees(0.5)


def test_an_overflow_raises_as_pow_raises() -> None:
    with pytest.raises(OverflowError):
        powers.power(np.array([1.0, 1e300]), 3.5)
    with pytest.raises(OverflowError):
        1e300**3.5  # noqa: B018  (the scalar law's behaviour)


def test_a_numpy_that_rounds_otherwise_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """As numpy's AVX-512 routines would: one ulp off on some values."""
    real = np.power

    def off_by_an_ulp(x: np.ndarray, y: float) -> np.ndarray:
        out = real(x, y)
        return np.nextafter(out, np.inf) if np.ndim(out) and len(out) > 100 else out

    monkeypatch.setattr(powers.np, "power", off_by_an_ulp)
    powers._numpy_agrees.cache_clear()
    try:
        assert not powers._numpy_agrees(1.7)
        x = np.random.default_rng(1).uniform(0, 5, 1000)
        assert powers.power(x, 1.7).tobytes() == np.array([v**1.7 for v in x.tolist()]).tobytes()
    finally:
        powers._numpy_agrees.cache_clear()
