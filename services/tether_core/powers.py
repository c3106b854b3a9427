"""x ** y for arrays, bit for bit what the scalar laws get from Python's float ``**``.

Python's ``**`` on floats is the C library's ``pow`` (glibc's, correctly rounded in
nearly every case but not all). numpy's ``power`` with a scalar exponent calls the same
``pow`` per element, except in two cases that give other bits:

* exponents it computes another way: 2 (as ``x * x``), 0.5 (``sqrt``), 1, 0, -1 (and
  their kin): exact in themselves, so they differ from ``pow`` where ``pow`` is not
  (measured: 0.09 % of the values for 2 and 0.5 on this machine);
* a build and CPU on which numpy dispatches ``power`` to its own SIMD routines (AVX-512
  with SVML), which round differently in the last bit.

So :func:`power` uses numpy where a probe of the exponent over values of every
magnitude agrees with ``pow`` bit for bit, once per exponent and process, and the
element-wise loop (about ten times slower) elsewhere. The probe cannot prove agreement
on every double, but the SIMD routines and the special cases it guards against differ
on a large share of values, and tests/test_formation_batch.py compares the batch laws
with the scalar laws on every run of the suite.
"""

from __future__ import annotations

import contextlib
import functools

import numpy as np

_SPECIAL = frozenset({0.0, 0.5, -0.5, 1.0, -1.0, 2.0, -2.0, 3.0, 1.0 / 3.0, 0.25, 4.0})
_PROBE = np.exp(np.linspace(np.log(1e-300), np.log(1e300), 4001))
_PROBE = np.concatenate([_PROBE, np.random.default_rng(0).uniform(1e-6, 1e3, 4000)])


def power(x: np.ndarray, y: float) -> np.ndarray:
    """``x ** y`` element by element, as Python's float ``**`` (C ``pow``) gives it, with
    its exceptions too (OverflowError where the result is too large)."""
    x = np.asarray(x, dtype=np.float64)
    if _numpy_agrees(float(y)) and not (x < 0.0).any():  # (a negative base: Python's complex)
        with np.errstate(all="ignore"):
            out: np.ndarray = np.power(x, y)
        if np.isfinite(out).all() or not np.isfinite(x).all():
            return out
    return np.array([v**y for v in x.tolist()], dtype=np.float64)  # raises as ** raises


@functools.cache
def _numpy_agrees(y: float) -> bool:
    """Whether numpy's power with exponent ``y`` gives pow's bits on the probe (cached)."""
    if y in _SPECIAL or y != y:
        return False
    with np.errstate(all="ignore"):
        vectorised = np.power(_PROBE, y)
    looped = np.full(len(_PROBE), np.nan)
    for k, v in enumerate(_PROBE.tolist()):
        with contextlib.suppress(OverflowError):  # Python raises where C gives inf: skipped
            looped[k] = v**y
    kept = ~np.isnan(looped)
    return bool(np.array_equal(vectorised[kept], looped[kept]))
