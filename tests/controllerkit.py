"""Controllers that misbehave on purpose, for the tests of faults in users' code. Named in
scenarios as ``controllerkit:NAME``; the tests put tests/ on PYTHONPATH so that agent
processes import this module too."""

from __future__ import annotations

import math

import tether
from tether_agent.laws import Formation


class _PaperFormation(tether.Controller):
    """The paper's formation law, called agent by agent through the public API."""

    dynamics = ("single_integrator",)

    def __init__(self, agent: tether.AgentInfo, params: tether.Params) -> None:
        super().__init__(agent, params)
        self.law = Formation(agent, Formation.Params())

    def step(self, reading: tether.Reading) -> tether.Command:
        return self.law.step(reading)


class RaiseAt(_PaperFormation):
    """Raises at the given ticks (with the tick in the message if ``vary``, so that every
    error differs)."""

    class Params(tether.Params):
        ticks: tuple[int, ...] = ()
        vary: bool = False

    def step(self, reading: tether.Reading) -> tether.Command:
        if reading.tick in self.params.ticks:
            raise RuntimeError(f"boom at {reading.tick}" if self.params.vary else "boom")
        return super().step(reading)


class NaNAt(_PaperFormation):
    """Answers NaN (not a command) at the given ticks."""

    class Params(tether.Params):
        ticks: tuple[int, ...] = ()

    def step(self, reading: tether.Reading) -> tether.Command:
        if reading.tick in self.params.ticks:
            return tether.Command(control=(math.nan, 0.0))
        return super().step(reading)


class BadInit(tether.Controller):
    """A controller whose constructor raises."""

    def __init__(self, agent: tether.AgentInfo, params: tether.Params) -> None:
        raise ValueError(f"no calibration for {agent.id}")


class Still(tether.Controller):
    """Holds still; any dynamics."""

    def step(self, reading: tether.Reading) -> tether.Command:
        return tether.Command(control=(0.0, 0.0))


class OnlyUnicycles(Still):
    dynamics = ("unicycle",)


class NotAController:
    pass


class Chatter(tether.Controller["Chatter.Params"]):
    """Says who it is and what it heard; moves by what it heard (so the trajectory
    depends on every delivery): consensus plus a drift of 0.01 m/s per message."""

    class Params(tether.Params):
        size: int = 0  # pad the message to about this many bytes
        gain: float = 0.2

    def __init__(self, agent: tether.AgentInfo, params: Chatter.Params) -> None:
        super().__init__(agent, params)
        self.heard: list[tuple[int, str, int]] = []  # (tick, sender, its tick)

    def step(self, reading: tether.Reading) -> tether.Command:
        for sender, message in reading.messages.items():
            self.heard.append((reading.tick, sender, message["tick"]))
        u = self.params.gain * reading.neighbor_rel.sum(axis=0)
        drift = 0.01 * len(reading.messages)
        return tether.Command(
            control=(float(u[0]) + drift, float(u[1])),
            message={"tick": reading.tick, "from": self.agent.id,
                     "heard": sorted(reading.messages), "pad": "x" * self.params.size})
