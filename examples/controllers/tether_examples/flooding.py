"""Flooding: the informed robot's goal reaches every agent of a connected team over
neighbour messages, one hop a tick.

An informed agent knows the goal (``params.goal``) from the start; every agent that
knows it broadcasts ``{"goal": [x, y], "hops": h}`` with each command, h being its own
distance in hops from an informed agent as far as it knows (0 for an informed one). An
agent that hears of the goal takes the smallest hop count it hears, plus one. Messages
of tick k arrive with the readings of state k+1, so an agent h hops away hears of the
goal at tick h: the goal reaches the whole team in as many ticks as the informed
agent's eccentricity in the communication graph (the hop diameter, seen from one end).
``phi`` is the tick at which this agent first knew the goal (-1 until then). The agents
do not move (a single-integrator or unicycle zero command): the graph stays as it
started, so the count can be checked against it (tests/test_user_controllers.py).
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import Field

import tether


class Flood(tether.Controller["Flood.Params"]):
    """Floods the informed agents' goal to the team, one hop a tick; phi is the tick at
    which the agent first knew it."""

    class Params(tether.Params):
        goal: tuple[float, float] | None = Field(
            default=None, description="The goal the informed agents know (m); required "
            "for an informed agent.")

    def __init__(self, agent: tether.AgentInfo, params: Flood.Params) -> None:
        super().__init__(agent, params)
        if agent.informed and params.goal is None:
            raise ValueError(f"{agent.id} is informed and params.goal is not set")
        self.goal = list(params.goal) if agent.informed and params.goal else None
        self.hops = 0 if self.goal is not None else -1
        self.known_at = 0 if self.goal is not None else -1

    def step(self, reading: tether.Reading) -> tether.Command:
        for message in reading.messages.values():
            got = _flood(message)
            if got is not None and (self.hops < 0 or got[1] + 1 < self.hops):
                self.goal, self.hops = got[0], got[1] + 1
                if self.known_at < 0:
                    self.known_at = reading.tick
        message = None if self.goal is None else {"goal": self.goal, "hops": self.hops}
        return tether.Command(control=(0.0, 0.0), phi=float(self.known_at), message=message)


def _flood(message: Any) -> tuple[list[float], int] | None:
    """A flooding message's goal and hop count, or None for anything else."""
    if not (isinstance(message, dict) and isinstance(message.get("hops"), int)):
        return None
    goal = message.get("goal")
    if not (isinstance(goal, list) and len(goal) == 2
            and all(isinstance(v, float) and math.isfinite(v) for v in goal)):
        return None
    return goal, message["hops"]
