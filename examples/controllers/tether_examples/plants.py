"""A plant written the way a user of Tether writes one: a point mass with linear drag,

    p'' = a - c p',

state x, y, vx, vy (no heading), control [ax, ay], given as its derivative so that
Tether integrates it (explicit Euler, or ``integrator: rk4``). Registered in the
entry-point group ``tether.dynamics`` as ``drag-point`` (pyproject.toml); a scenario
names it as ``dynamics: {use: drag-point, params: {drag: 0.5}}``.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

import tether


class DragPointParams(tether.Params):
    drag: float = Field(0.5, ge=0, le=1e3, description="Linear drag coefficient c (1/s).")
    max_accel: float | None = Field(None, gt=0, description="|ax| and |ay| at most "
                                    "(m/s^2); null for none.")


class DragPoint(tether.Dynamics[DragPointParams]):
    """A point mass with linear drag: p'' = a - c p'. State x, y, vx, vy; control [ax, ay]."""

    state = ("x", "y", "theta", "vx", "vy")
    control = ("ax", "ay")

    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        a = self.params.max_accel
        limit = (-np.inf, np.inf) if a is None else (-a, a)
        return (limit, limit)

    def derivative(self, state: np.ndarray, control: np.ndarray) -> np.ndarray:
        c = self.params.drag
        out = np.zeros_like(state)
        out[:, 0] = state[:, 3]
        out[:, 1] = state[:, 4]
        out[:, 3] = control[:, 0] - c * state[:, 3]
        out[:, 4] = control[:, 1] - c * state[:, 4]
        return out
