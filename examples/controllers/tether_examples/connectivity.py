"""The paper's formation law, and at the same time each agent's own estimate of the
algebraic connectivity lambda_2 of the team's graph, after P. Yang, R. A. Freeman, G. J.
Gordon, K. M. Lynch, S. S. Srinivasa and R. Sukthankar, "Decentralized estimation and
control of graph connectivity for mobile sensor networks", Automatica 46(2), 2010.

Power iteration on the graph Laplacian L, decentralised: agent i keeps y_i, one entry of
an estimate of the Fiedler vector, and runs

    y_i += h (-k1 z1_i - k2 sum_{j in N_i} (y_i - y_j) - k3 (z2_i - 1) y_i)

where z1_i and z2_i are its PI average-consensus estimates (Freeman, Yang and Lynch 2006)
of the team's mean of y and of y^2:

    z_i += h (gamma (a_i - z_i) - kp sum_j (z_i - z_j) + ki sum_j (w_i - w_j))
    w_i += h (-ki sum_j (z_i - z_j)),       a_i = y_i (for z1), y_i^2 (for z2).

At the equilibrium y is a Fiedler vector with mean(y^2) = 1 - k2 lambda_2 / k3, so
each agent's estimate is lambda_i = (k3 / k2) (1 - z2_i), sent as its ``phi``. N_i are the
agents whose message reached it this tick (those within the communication radius when
they sent it): each agent broadcasts (y, z1, w1, z2, w2) with every command and updates
once per tick with what it heard, so the iteration is synchronous, one round a tick.
The estimator's step h is its own time scale (not dt): an Euler step of it must be
stable for the largest degree of the graph (h kp deg_max < 1), so its gains are small
next to the continuous-time paper's; docs/experiments.md gives the ones used and why.
A lost message drops that neighbour from the sums for that tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from pydantic import Field

import tether

STATE = ("y", "z1", "w1", "z2", "w2")


class Lambda2Formation(tether.Controller["Lambda2Formation.Params"]):
    """The paper's formation law, and an estimate of lambda_2 by Yang et al.'s power
    iteration with PI average consensus over neighbour messages (phi: the estimate)."""

    class Params(tether.Params):
        k1: float = Field(default=0.72, gt=0, description="Gain on the mean of y (removes "
                          "the constant eigenvector).")
        k2: float = Field(default=0.1, gt=0, description="Gain on the Laplacian term.")
        k3: float = Field(default=0.6, gt=0, description="Gain on the normalisation "
                          "mean(y^2) = 1; k3 / k2 must exceed lambda_2.")
        gamma: float = Field(default=0.5, gt=0, description="PI consensus: tracking gain.")
        kp: float = Field(default=0.2, ge=0, description="PI consensus: proportional gain.")
        ki: float = Field(default=0.2, ge=0, description="PI consensus: integral gain.")
        step: float = Field(default=0.2, gt=0, le=1, description="The estimator's Euler "
                            "step per tick (its own time scale).")

    dynamics = ("single_integrator",)
    tasks = ("formation",)

    def __init__(self, agent: tether.AgentInfo, params: Lambda2Formation.Params) -> None:
        super().__init__(agent, params)
        self.law = tether.Formation(agent, tether.Params())
        y = float(agent.rng.uniform(-1.0, 1.0))
        self.x = {"y": y, "z1": y, "w1": 0.0, "z2": y * y, "w2": 0.0}

    def estimate(self) -> float:
        """This agent's lambda_2: (k3 / k2) (1 - z2)."""
        p = self.params
        return p.k3 / p.k2 * (1.0 - self.x["z2"])

    def step(self, reading: tether.Reading) -> tether.Command:
        command = self.law.step(reading)
        heard = [m for m in (_state(v) for v in reading.messages.values()) if m is not None]
        if reading.tick > 0:  # (tick 0: nobody has said anything yet)
            self.x = self._update(heard)
        return tether.Command(control=command.control, phi=self.estimate(),
                              message=[self.x[k] for k in STATE])

    def _update(self, heard: Sequence[dict[str, float]]) -> dict[str, float]:
        p, x, h = self.params, self.x, self.params.step

        def diff(key: str) -> float:  # sum over the neighbours heard of (x_i - x_j)
            total = 0.0
            for other in heard:
                total += x[key] - other[key]
            return total

        y = x["y"]
        out = {"y": y + h * (-p.k1 * x["z1"] - p.k2 * diff("y") - p.k3 * (x["z2"] - 1.0) * y)}
        for z, w, a in (("z1", "w1", y), ("z2", "w2", y * y)):
            dz, dw = diff(z), diff(w)
            out[z] = x[z] + h * (p.gamma * (a - x[z]) - p.kp * dz + p.ki * dw)
            out[w] = x[w] + h * (-p.ki * dz)
        return out


def _state(message: Any) -> dict[str, float] | None:
    """A neighbour's (y, z1, w1, z2, w2), or None for anything else (another law's)."""
    if not (isinstance(message, list) and len(message) == len(STATE)):
        return None
    if not all(isinstance(v, float) and math.isfinite(v) for v in message):
        return None
    return dict(zip(STATE, message, strict=True))
