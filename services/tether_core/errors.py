"""The exception tree of Tether: every error it raises on purpose, in one place.

TetherError
├── InputError               bad input, found before anything starts: exit code 2
│   ├── ScenarioError        the scenario cannot be run
│   │   ├── ScenarioInvalid  the file parsed but broke the schema or a cross-field rule
│   │   └── PlacementError   random placement could not find a feasible start
│   ├── RunDirectoryError    a directory that is not the run (or campaign) a command needs
│   ├── HostsError           a deploy hosts file that cannot be deployed
│   ├── ReplayError          bad flags or files for `tether replay`
│   ├── RunIdInUse           another run on this machine holds the run id given
│   └── UsageError           a flag's value that cannot work (a run id, a port, a tick)
├── SimulationError          something went wrong while a run was going: exit code 1
│   ├── ControllerError      a controller (users' code) failed to build
│   └── DeployError          a host of a deployment could not do its part
├── WireError                a payload on the bus that is not a valid message (dropped)
└── ViewerUnavailable        the viewer asked for cannot be had (no `rerun`, a port in use)

Messages are full sentences that name the cause; an InputError carries one
:class:`Problem` per thing wrong, each with its path, all reported together.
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


class InputError(TetherError):
    """Bad input (a file, a flag, a directory): nothing was started or written. Exit 2."""

    def __init__(self, problems: list[Problem] | list[str] | str, source: str = "") -> None:
        if isinstance(problems, str):
            problems = [problems]
        self.problems = [p if isinstance(p, Problem) else Problem("", p) for p in problems]
        self.source = source
        super().__init__("\n".join(self.lines()))

    def lines(self) -> list[str]:
        """One line per problem, prefixed by the source file when known."""
        prefix = f"{self.source}: " if self.source else ""
        return [f"{prefix}{p}" for p in self.problems]


class ScenarioError(InputError):
    """The scenario cannot be run; raised before any process or file is created."""


class ScenarioInvalid(ScenarioError):
    """The scenario broke the schema or a cross-field rule."""


class PlacementError(ScenarioError):
    """Random placement found no start that meets the feasibility rules."""


class RunDirectoryError(InputError):
    """A directory that is not what the command needs: not a (finished) run directory, or
    not a campaign's, or one that already holds a run."""


class HostsError(InputError):
    """The hosts file (or its combination with the scenario) cannot be deployed."""


class ReplayError(InputError):
    """Bad input to the replay: one sentence per problem, naming the flag or file."""


class UsageError(InputError):
    """A flag's value that cannot work, e.g. a run id that is not one key chunk."""


class RunIdInUse(InputError):
    """Another run on this machine has this run id: the two would share every key."""


class SimulationError(TetherError):
    """A run failed after it started."""


class ControllerError(SimulationError):
    """An agent's controller could not be built (its constructor raised): the run stops
    before tick 0, naming the agent."""


class DeployError(SimulationError):
    """A host could not do its part; the message names the host."""

    def __init__(self, host: str, message: str) -> None:
        self.host = host
        super().__init__(f"host {host}: {message}")


class WireError(TetherError):
    """A payload that is not a valid message of the expected kind."""


class ViewerUnavailable(TetherError):
    """The viewer asked for cannot be opened: the `rerun` command is missing, a port is in
    use, or no viewer answers at the URL."""
