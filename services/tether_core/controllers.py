"""The paper's laws as per-agent controllers: the task parameters one agent knows, and its
one piece of state; and the command an agent answers a tick with.

The world never calls these; tether_agent.laws wraps them as controllers of the
public API, built once per agent and fed that agent's readings in tick order.
"""

from __future__ import annotations

from dataclasses import dataclass

from tether_core.formation import FormationParams, formation_control
from tether_core.reading import SensorReading
from tether_core.rendezvous import HeadingMemory, RendezvousParams, rendezvous_control


@dataclass(frozen=True)
class Command:
    """An agent's answer to one reading: the control vector and phi_i (diagnostic), and a
    neighbour message to broadcast (packed as msgpack), or why the one it gave was not
    sent."""

    tick: int
    control: tuple[float, float]  # [ux, uy] or [v, w]
    phi: float
    message: bytes | None = None
    message_error: str = ""


class FormationController:
    """Stateless: u_i = -K grad phi_i of the current reading."""

    def __init__(self, params: FormationParams) -> None:
        self.params = params

    def step(self, reading: SensorReading) -> Command:
        control, phi = formation_control(reading, self.params)
        return Command(reading.tick, control, phi)


class RendezvousController:
    """Carries theta_d of the previous tick, for the d(theta_d)/dt estimate."""

    def __init__(self, params: RendezvousParams) -> None:
        self.params = params
        self.memory: HeadingMemory | None = None

    def step(self, reading: SensorReading) -> Command:
        control, phi, self.memory = rendezvous_control(reading, self.params, self.memory)
        return Command(reading.tick, control, phi)


# Below this many agents a batch goes agent by agent: numpy's per-call cost outweighs
# what vectorising saves (both give the same bits).
SMALL_BATCH = 24
