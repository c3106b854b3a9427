"""The paper's two plants under forward Euler with zero-order hold, in one function: the
integrator Tether had before plants were plug-ins (tether_core.plants), kept as the
reference its built-in ``single_integrator`` and ``unicycle`` are tested against, bit
for bit (tests/test_plants.py).

q[k+1] = q[k] + dt * f(q[k], u[k]) for every agent, in agent order (DESIGN.md).
Single integrators: (x, y) += dt * u, theta stays 0. Unicycles: (x, y) +=
dt * v * (cos theta, sin theta), theta += dt * w, wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tether_core.geometry import FloatArray, wrap_angles


def euler_step(
    pose: FloatArray, control: FloatArray, unicycle: NDArray[np.bool_], dt: float
) -> FloatArray:
    """The next pose (N, 3) from pose (N, 3), control (N, 2) and the unicycle mask (N,)."""
    nxt = pose.copy()
    single = ~unicycle
    nxt[single, 0] = pose[single, 0] + dt * control[single, 0]
    nxt[single, 1] = pose[single, 1] + dt * control[single, 1]
    theta = pose[unicycle, 2]
    v = control[unicycle, 0]
    nxt[unicycle, 0] = pose[unicycle, 0] + dt * (v * np.cos(theta))
    nxt[unicycle, 1] = pose[unicycle, 1] + dt * (v * np.sin(theta))
    nxt[unicycle, 2] = wrap_angles(theta + dt * control[unicycle, 1])
    return nxt
