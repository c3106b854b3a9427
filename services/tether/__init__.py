"""Tether's public API: what a controller is written against.

    import tether

    class Consensus(tether.Controller["Consensus.Params"]):
        class Params(tether.Params):
            gain: float = 1.0

        def step(self, reading: tether.Reading) -> tether.Command:
            u = self.params.gain * reading.neighbor_rel.sum(axis=0)
            return tether.Command(control=(u[0], u[1]))

Register it in your package's entry points (group ``tether.controllers``) or
name it in a scenario as ``use: package.module:Consensus``; docs/controllers.md
has the whole story. The paper's two laws are here too (``Formation``,
``Rendezvous``), to build on. A plant is a ``tether.Dynamics`` (entry-point group
``tether.dynamics``; docs/dynamics.md), the built-in ones here too
(``SingleIntegrator``, ``Unicycle``, ``DoubleIntegrator``). Everything else in Tether
is internal.
"""

from importlib.metadata import PackageNotFoundError, version

from tether_agent.api import AgentInfo, Batch, Command, Controller, Params, Reading
from tether_agent.laws import Formation, Rendezvous
from tether_core.errors import (
    ControllerError,
    InputError,
    ScenarioError,
    SimulationError,
    TetherError,
)
from tether_core.plants import DoubleIntegrator, Dynamics, SingleIntegrator, Unicycle
from tether_schemas.scenario import FormationTask, FreeTask, RendezvousTask

try:
    __version__ = version("tether-cosim")
except PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "0+unknown"



def __getattr__(name: str) -> object:
    """``tether.envs`` (learned controllers, docs/learning.md) on first use."""
    if name == "envs":
        import importlib

        return importlib.import_module("tether.envs")
    raise AttributeError(f"module 'tether' has no attribute {name!r}")


__all__ = [
    "AgentInfo",
    "Batch",
    "Command",
    "Controller",
    "ControllerError",
    "DoubleIntegrator",
    "Dynamics",
    "Formation",
    "FormationTask",
    "FreeTask",
    "InputError",
    "Params",
    "Reading",
    "Rendezvous",
    "RendezvousTask",
    "ScenarioError",
    "SimulationError",
    "SingleIntegrator",
    "TetherError",
    "Unicycle",
    "__version__",
]
