"""An agent's action: its control, bounded per dynamics, and optionally the numbers of a
neighbour message; and the one clip that the environment and the ``policy`` controller
both apply, so that the control a policy's output becomes is the same float64s in both.

* single_integrator: ux, uy (m/s), each in [-max_speed, max_speed];
* unicycle: v (m/s) in [-max_speed, max_speed] ([0, max_speed] without ``reverse``),
  w (rad/s) in [-max_turn_rate, max_turn_rate];

* any other plant (a double integrator, a plug-in): its two controls, each within the
  plant's own bounds where it declares finite ones, else within [-max_control, max_control];

then, with ``messages: m > 0``, m numbers in [-1, 1] sent to the neighbours as a list
(tether.Command's message), which their observation reads with ``messages: m``.

A kind of plant whose action bounds are not its control's bounds adds its row to
``CONTROL_BOUNDS``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tether_core.plants import UNBOUNDED, Bounds

MAX_MESSAGE_FLOATS = 64


class Action(BaseModel):
    """The bounds of an agent's action (the module's docstring has the table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    max_speed: float = Field(default=1.0, gt=0, le=1e6,
                             description="Bound of each velocity component of a single "
                             "integrator, and of a unicycle's linear speed v (m/s).")
    max_turn_rate: float = Field(default=2.0, gt=0, le=1e6,
                                 description="Bound of a unicycle's turn rate w (rad/s).")
    max_control: float = Field(default=1.0, gt=0, le=1e6,
                               description="Bound of each control of any other plant (a "
                               "double integrator's ax, ay) where the plant declares no "
                               "finite bound of its own.")
    reverse: bool = Field(default=True, description="Whether a unicycle may drive "
                          "backwards (v down to -max_speed; else from 0).")
    messages: int = Field(default=0, ge=0, le=MAX_MESSAGE_FLOATS,
                          description="Numbers in [-1, 1] after the control that the agent "
                          "sends its neighbours as a message; 0: no message.")

    @property
    def size(self) -> int:
        return 2 + self.messages

    def bounds(self, dynamics: str, plant: Bounds = UNBOUNDED
               ) -> tuple[np.ndarray, np.ndarray]:
        """Low and high of the action of an agent of this dynamics, whose plant saturates
        its controls to ``plant`` (AgentInfo.bounds)."""
        control = CONTROL_BOUNDS.get(dynamics)
        if control is not None:
            low, high = control(self)
        else:
            low = [lo if math.isfinite(lo) else -self.max_control for lo, _ in plant]
            high = [hi if math.isfinite(hi) else self.max_control for _, hi in plant]
        return (np.array([*low, *[-1.0] * self.messages]),
                np.array([*high, *[1.0] * self.messages]))

    def clip(self, action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """Actions (n, size) clipped into [low, high] (a NaN stays a NaN: the command is
        then dropped as any non-finite command)."""
        return np.clip(np.asarray(action, dtype=np.float64), low, high)


def _single_integrator(a: Action) -> tuple[list[float], list[float]]:
    return [-a.max_speed, -a.max_speed], [a.max_speed, a.max_speed]


def _unicycle(a: Action) -> tuple[list[float], list[float]]:
    return ([-a.max_speed if a.reverse else 0.0, -a.max_turn_rate],
            [a.max_speed, a.max_turn_rate])


CONTROL_BOUNDS: dict[str, Callable[[Action], tuple[list[float], list[float]]]] = {
    "single_integrator": _single_integrator,
    "unicycle": _unicycle,
}


def message_of(row: np.ndarray, action: Action) -> list[float] | None:
    """The message a clipped action row sends (None without message numbers)."""
    if not action.messages:
        return None
    return [float(v) for v in row[2 : 2 + action.messages]]
