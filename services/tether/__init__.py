"""Tether's public API: what a controller is written against.

    import tether

    class Consensus(tether.Controller):
        class Params(tether.Params):
            gain: float = 1.0

        def step(self, reading: tether.Reading) -> tether.Command:
            u = self.params.gain * reading.neighbor_rel.sum(axis=0)
            return tether.Command(control=(u[0], u[1]))

Register it in your package's entry points (group ``tether.controllers``) or
name it in a scenario as ``use: package.module:Consensus``; docs/controllers.md
has the whole story. Everything else in Tether is internal.
"""

from tether_agent.api import AgentInfo, Batch, Command, Controller, Params, Reading

__all__ = ["AgentInfo", "Batch", "Command", "Controller", "Params", "Reading"]
