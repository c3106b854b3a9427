"""The exception tree of Tether.

TetherError
├── ScenarioError        bad input, found before anything starts (exit code 2)
│   ├── ScenarioInvalid  the file parsed but broke the schema or a cross-field rule
│   └── PlacementError   random placement could not find a feasible start
└── SimulationError      something went wrong while a run was going
    └── ControllerError  a controller (users' code) failed to build
"""

from __future__ import annotations

from dataclasses import dataclass


class TetherError(Exception):
    """Base of every error Tether raises on purpose."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input, at a field path such as ``agents[3].start``."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class ScenarioError(TetherError):
    """The scenario cannot be run; raised before any process or file is created."""

    def __init__(self, problems: list[Problem] | str, source: str = "") -> None:
        if isinstance(problems, str):
            problems = [Problem("", problems)]
        self.problems = list(problems)
        self.source = source
        super().__init__("\n".join(self.lines()))

    def lines(self) -> list[str]:
        """One line per problem, prefixed by the source file when known."""
        prefix = f"{self.source}: " if self.source else ""
        return [f"{prefix}{p}" for p in self.problems]


class ScenarioInvalid(ScenarioError):
    """The scenario broke the schema or a cross-field rule."""


class PlacementError(ScenarioError):
    """Random placement found no start that meets the feasibility rules."""


class SimulationError(TetherError):
    """A run failed after it started."""


class ControllerError(SimulationError):
    """An agent's controller could not be built (its constructor raised): the run stops
    before tick 0, naming the agent."""
