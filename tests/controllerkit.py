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
