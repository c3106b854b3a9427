"""The benchmark's talking agents: the paper's formation law, unchanged, and a message of
a fixed size sent with every command (bench/suite.py's "messages" rows: the cost of
neighbour messages against the same run without them)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

import tether
from tether_agent.api import BatchAnswer
from tether_agent.laws import Formation
from tether_core.reading import SensorReading


class Talking(Formation):
    """Formation, plus ``size`` bytes (packed) to the neighbours every tick."""

    class Params(tether.Params):
        size: int = Field(default=64, ge=3, le=65536, description="Packed message bytes.")

    def _say(self) -> bytes:
        return bytes(self.params.size - 2)  # a bin 8: 2 bytes of header, then the data

    def _step_plain(self, reading: SensorReading) -> tether.Command:
        command = super()._step_plain(reading)  # the paper's law's own fast path
        return tether.Command(command.control, command.phi, message=self._say())

    @classmethod
    def step_batch(cls, controllers: Sequence[Talking],  # type: ignore[override]
                   batch: tether.Batch) -> BatchAnswer:
        answer = super().step_batch(controllers, batch)
        messages = [c._say() for c in controllers]
        if isinstance(answer, list):
            return [tether.Command(a.control, a.phi, message=m)
                    for a, m in zip(answer, messages, strict=True)]
        control, phi = answer[0], answer[1]
        return np.asarray(control), np.asarray(phi), messages
