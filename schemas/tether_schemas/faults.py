"""Fault injection and sensor noise: the optional `faults:` and `noise:` sections.

Times are simulated seconds from the start of the run; windows are [from, to).
Every fault, and everything that follows from it, is recorded as an event.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)
Num = Annotated[float, Field(strict=True)]
Seconds = Annotated[float, Field(strict=True, ge=0)]
MAX_FAULTS = 1000
MAX_DELAY_TICKS = 1000


class _Window(BaseModel):
    model_config = _CONFIG
    start: Seconds = Field(alias="from", description="Start of the window (s, inclusive).")
    end: Seconds = Field(alias="to", description="End of the window (s, exclusive).")

    @model_validator(mode="after")
    def _ordered(self) -> _Window:
        if self.end <= self.start:
            raise ValueError(f"the window ends (to: {self.end:g}) before it starts "
                             f"(from: {self.start:g}); expected from < to")
        return self


class KillAgent(BaseModel):
    """SIGKILL an agent's process at ``at`` (distributed runs; the orchestrator restarts it)."""

    model_config = _CONFIG
    kind: Literal["kill_agent"]
    agent: str = Field(description="The agent whose process is killed.")
    at: Seconds = Field(description="When (s).")


class StallAgent(BaseModel):
    """Freeze an agent's process (SIGSTOP) at ``at`` for ``duration`` seconds of wall time."""

    model_config = _CONFIG
    kind: Literal["stall_agent"]
    agent: str = Field(description="The agent whose process is stalled.")
    at: Seconds = Field(description="When (s).")
    duration: Num = Field(gt=0, le=3600, description="How long, in wall-clock seconds.")


class DropMessages(_Window):
    """Lose an agent's sensor readings, commands or incoming neighbour messages with a
    probability, in a window."""

    kind: Literal["drop_messages"]
    agent: str | None = Field(
        None, description="Whose messages are lost (sensor, command: required; neighbour: "
        "the recipient, or omitted for every agent).")
    channel: Literal["sensor", "command", "neighbour"] = Field(
        description="Which: its sensor readings, its commands, or the neighbour messages it "
        "receives (each link on its own).")
    probability: Num = Field(ge=0, le=1, description="Chance that each message is lost.")

    @model_validator(mode="after")
    def _agent_given(self) -> DropMessages:
        if self.agent is None and self.channel != "neighbour":
            raise ValueError(f"agent is required for channel {self.channel} (only the "
                             "neighbour channel may omit it: every agent)")
        return self


class Delay(_Window):
    """Deliver an agent readings that are ``ticks`` ticks old, or the neighbour messages
    sent to it ``ticks`` ticks late, in a window."""

    kind: Literal["delay"]
    agent: str = Field(description="Whose readings (or incoming messages) are delayed.")
    ticks: int = Field(ge=1, le=MAX_DELAY_TICKS, strict=True, description="Age in ticks.")
    channel: Literal["sensor", "neighbour"] = Field(
        "sensor", description="sensor: its readings are old; neighbour: the messages sent to "
        "it arrive this many ticks later than the next reading.")


class Partition(_Window):
    """Cut the listed agents off from the world (no readings, no commands, no neighbour
    messages either way), in a window."""

    kind: Literal["partition"]
    agents: list[str] = Field(min_length=1, description="The agents cut off.")


Fault = Annotated[KillAgent | StallAgent | DropMessages | Delay | Partition,
                  Field(discriminator="kind")]
FAULT_KINDS = ("kill_agent", "stall_agent", "drop_messages", "delay", "partition")
FAULT_MODELS: dict[str, type[BaseModel]] = {
    "kill_agent": KillAgent, "stall_agent": StallAgent, "drop_messages": DropMessages,
    "delay": Delay, "partition": Partition,
}


class NoiseConfig(BaseModel):
    """Seeded Gaussian noise on the ranges and bearings the sensor reports."""

    model_config = _CONFIG
    range_std: Num = Field(0.0, ge=0, le=10, description="Standard deviation of ranges (m).")
    bearing_std: Num = Field(0.0, ge=0, le=3.2,
                             description="Standard deviation of bearings (rad).")
