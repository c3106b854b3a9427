"""The messages on the bus, as pydantic models (msgpack on the wire, floats as float64).

Each message has a ``kind``; :data:`Message` is the union discriminated by it.
Receivers validate at the edge with :func:`tether_bus.codec.decode`; senders
build the plain dicts directly (tether_bus.codec), which these models describe.
"""

from __future__ import annotations

from collections.abc import Sized
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, RootModel, model_validator

_WIRE = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec2 = tuple[Finite, Finite]
Vec3 = tuple[Finite, Finite, Finite]
MAX_EVENT_DEPTH = 16  # an event's own fields: the run_stop event's metrics nest 3 deep
MAX_TICK = 10**9  # far past any run; bounds what a peer can make the world or an agent hold
MAX_MESSAGES = 10_000  # neighbour messages in one reading: one per other agent at most
MAX_OWN = 64  # an agent's own state variables beyond x, y, theta (its plant's)
ErrorText = Annotated[str, Field(max_length=500)]
Tick = Annotated[int, Field(ge=0, le=MAX_TICK, description="Lock-step tick number k.")]


def same_lengths(ids: Sized, rel: Sized, heading: Sized) -> bool:
    """A reading's neighbour fields agree: one id, one p_j - p_i, one heading each."""
    return len(ids) == len(rel) == len(heading)


class SensorMsg(BaseModel):
    """world -> one agent: what that agent's range sensor sees of state k."""

    model_config = _WIRE
    kind: Literal["sensor"] = "sensor"
    tick: Tick
    t: Finite = Field(description="Simulated time of state k, k * dt (s).")
    neighbor_ids: list[str] = Field(description="Agents within the sensing radius, in agent order.")
    neighbor_rel: list[Vec2] = Field(description="p_j - p_i for each neighbour (m).")
    neighbor_heading: list[Finite] = Field(description="wrap(theta_j - theta_i) per neighbour.")
    obstacle_rel: list[Vec2] = Field(description="p_k - p_i for each obstacle in range (m).")
    boundary: Vec2 = Field(description="Nearest workspace-boundary point minus p_i (m).")
    heading: Finite = Field(description="Own compass heading theta_i (rad).")
    position: Vec2 | None = Field(None, description="Own absolute position; informed agents only.")
    messages: dict[str, Any] = Field(
        default_factory=dict, max_length=MAX_MESSAGES,
        description="Neighbour messages sent with the commands of tick k-1 by agents within "
        "network.comm_radius: sender id -> its value (any msgpack value), in agent order. "
        "Absent or empty when none arrived.")
    own: dict[str, Finite] = Field(
        default_factory=dict, max_length=MAX_OWN,
        description="The agent's own state beyond x, y, theta, its plant's (e.g. a double "
        "integrator's {vx, vy}: an odometer, not a position). Absent or empty for plants "
        "without one (single_integrator, unicycle).")

    @model_validator(mode="after")
    def _same_lengths(self) -> SensorMsg:
        if not same_lengths(self.neighbor_ids, self.neighbor_rel, self.neighbor_heading):
            raise ValueError("neighbor_ids, neighbor_rel and neighbor_heading differ in length")
        return self


class CommandMsg(BaseModel):
    """one agent -> world: the control for tick k, [ux, uy] or [v, w]."""

    model_config = _WIRE
    kind: Literal["command"] = "command"
    tick: Tick
    control: Vec2 = Field(description="Single integrator [ux, uy] (m/s) or unicycle [v, w].")
    phi: Finite = Field(description="The agent's phi_i at its reading (diagnostic, in [0, 1]).")
    message: Any = Field(
        None, description="A neighbour message to broadcast with this command: any msgpack "
        "value (None, bool, int, float, str, bytes, lists, maps with str keys) of at most "
        "network.max_message_bytes packed. Absent or null: none.")
    message_error: ErrorText = Field(
        "", description="Why the controller's message was not sent (too large, not a msgpack "
        "value); the world records a message_error event.")


class NoCommandMsg(BaseModel):
    """one agent -> world: no command for tick k, and why, so that the world applies the
    miss policy at once instead of waiting for the deadline."""

    model_config = _WIRE
    kind: Literal["no_command"] = "no_command"
    tick: Tick
    reason: Literal["controller_error", "invalid_command"] = Field(
        description="The agent's controller raised, or answered something that is not two "
        "finite numbers.")
    error: ErrorText = Field("", description="The exception or what was wrong, in a line.")


class HostFailure(BaseModel):
    """One agent of a host that answered without a command (as NoCommandMsg)."""

    model_config = _WIRE
    agent: int = Field(ge=0, description="Scenario index of the agent.")
    reason: Literal["controller_error", "invalid_command"]
    error: ErrorText = ""


Blob = Annotated[bytes, Field(max_length=64 * 1024 * 1024)]


class HostMessageError(BaseModel):
    """One agent of a host whose neighbour message was not sent (as CommandMsg's)."""

    model_config = _WIRE
    agent: int = Field(ge=0, description="Scenario index of the agent.")
    error: ErrorText


class HostSensorMsg(BaseModel):
    """world -> agent host (``--wire per-host``): the readings of the host's agents.

    The arrays of tether_core.reading.BatchReading as little-endian bytes (int64 for
    indices, float64 for values, uint8 for flags); row r belongs to agent
    ``agents[r]`` alone. tether_bus.codec checks the shapes.
    """

    model_config = _WIRE
    kind: Literal["host_sensor"] = "host_sensor"
    tick: Tick
    t: Finite
    agents: Blob = Field(description="int64 (n,): scenario indices of the agents with a reading.")
    starts: Blob = Field(description="int64 (n+1,): each agent's rows of the neighbour arrays.")
    neighbor: Blob = Field(description="int64 (E,): scenario index of each neighbour.")
    neighbor_rel: Blob = Field(description="float64 (E, 2): p_j - p_i (m).")
    neighbor_heading: Blob = Field(description="float64 (E,): wrap(theta_j - theta_i).")
    obstacle_starts: Blob = Field(description="int64 (n+1,): each agent's obstacle rows.")
    obstacle_rel: Blob = Field(description="float64 (M, 2): p_k - p_i (m).")
    boundary: Blob = Field(description="float64 (n, 2): nearest boundary point - p_i (m).")
    heading: Blob = Field(description="float64 (n,): own compass heading (rad).")
    informed: Blob = Field(description="uint8 (n,): 1 for informed agents.")
    position: Blob = Field(description="float64 (n, 2): own position if informed, else 0.")
    message_starts: Blob = Field(b"", description="int64 (n+1,): each agent's rows of the "
                                 "message arrays; empty when no agent has a message.")
    message_sender: Blob = Field(b"", description="int64 (M,): each message's sender.")
    message_offsets: Blob = Field(b"", description="int64 (M+1,): each message's bytes in "
                                  "message_blob.")
    message_blob: Blob = Field(b"", description="The messages, each packed as msgpack, end "
                               "to end.")
    own_names: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list, max_length=MAX_OWN,
        description="The columns of own: state names beyond x, y, theta; empty when no "
        "agent's plant has any.")
    own: Blob = Field(b"", description="float64 (n, len(own_names)): each agent's own state; "
                      "NaN where its plant has no such state.")


class HostCommandMsg(BaseModel):
    """agent host -> world (``--wire per-host``): one command per agent of the reading."""

    model_config = _WIRE
    kind: Literal["host_command"] = "host_command"
    tick: Tick
    agents: Blob = Field(description="int64 (n,): scenario indices, as in the reading.")
    control: Blob = Field(description="float64 (n, 2): each agent's control.")
    phi: Blob = Field(description="float64 (n,): each agent's phi_i.")
    failed: list[HostFailure] = Field(
        default_factory=list, max_length=100_000,
        description="The host's agents that answered this tick without a command, and why.")
    message_agents: Blob = Field(b"", description="int64 (K,): the agents that send a "
                                 "neighbour message with their command.")
    message_offsets: Blob = Field(b"", description="int64 (K+1,): each message's bytes in "
                                  "message_blob.")
    message_blob: Blob = Field(b"", description="The messages, each packed as msgpack.")
    message_errors: list[HostMessageError] = Field(
        default_factory=list, max_length=100_000,
        description="The host's agents whose message was not sent, and why.")


class StateMsg(BaseModel):
    """world -> anyone: state k, the commands applied to reach it, and its metrics."""

    model_config = _WIRE
    kind: Literal["state"] = "state"
    tick: Tick
    t: Finite
    agent_ids: list[str]
    pose: list[Vec3] = Field(description="x, y, theta per agent (theta 0 for single integrators).")
    control: list[Vec2] = Field(description="Commands applied from tick k-1 to k; empty at k = 0.")
    # NaN where an agent's command was missed (the model config refuses NaN elsewhere).
    phi: list[Annotated[float, Field(allow_inf_nan=True)]] = Field(
        description="phi_i reported with those commands (NaN if none).")
    metrics: dict[str, float | None] = Field(description="The per-tick metrics of state k.")
    links: list[tuple[int, int]] = Field(
        default_factory=list, max_length=10_000_000,
        description="The neighbour messages in the readings of state k, as [sender, "
        "recipient] scenario indices (absent when there are none).")
    own_names: list[str] = Field(
        default_factory=list, max_length=64,
        description="The names of the columns of own: the plants' state beyond x, y, "
        "theta (absent when no plant has any).")
    own: list[list[Annotated[float, Field(allow_inf_nan=True)]]] = Field(
        default_factory=list, max_length=10_000_000,
        description="Per agent, its plant's own state in the columns own_names (NaN where "
        "its plant has no such state): a double integrator's vx, vy, for the viewers' "
        "velocity arrows (absent when no plant has any).")


class EventMsg(BaseModel):
    """An event (edge_break, deadline_missed, run_start, ...): tick, t and its own fields."""

    model_config = ConfigDict(extra="allow", frozen=True)
    kind: str = Field(description="What happened.")
    tick: Tick
    t: float | None = None

    @model_validator(mode="after")
    def _json_fields(self) -> EventMsg:
        # Events end up as lines of events.jsonl: bytes, msgpack extension types or
        # nesting deep enough to exhaust json's recursion must be refused here, not there.
        todo: list[tuple[object, int]] = [(v, 1) for v in (self.model_extra or {}).values()]
        while todo:
            value, depth = todo.pop()
            if depth > MAX_EVENT_DEPTH:
                raise ValueError(f"nested more than {MAX_EVENT_DEPTH} levels deep")
            if isinstance(value, list):
                todo.extend((v, depth + 1) for v in value)
            elif isinstance(value, dict):
                if not all(isinstance(k, str) for k in value):
                    raise ValueError("a mapping key is not a string")
                todo.extend((v, depth + 1) for v in value.values())
            elif not (value is None or type(value) in (bool, int, float, str)):
                raise ValueError(f"a {type(value).__name__} is not a JSON value")
        return self


class ControlMsg(BaseModel):
    """orchestrator -> world: start the clock, or stop the run early (with the reason)."""

    model_config = _WIRE
    kind: Literal["start", "stop"]
    reason: str = ""


class CtlMsg(BaseModel):
    """operator -> world (a query on world/ctl): change or ask about the run's clock."""

    model_config = _WIRE
    kind: Literal["ctl"] = "ctl"
    op: Literal["pause", "resume", "step", "rate", "status", "stop"] = Field(
        description="pause: stop the clock at the next tick; resume; step: advance n ticks, "
        "then pause; rate: real-time factor (0: as fast as possible); status; stop the run.")
    n: int = Field(1, ge=1, le=MAX_TICK, description="Ticks to advance (step).")
    factor: Finite = Field(0.0, ge=0.0, le=1e6, description="Real-time factor (rate).")
    reason: str = Field("", max_length=500, description="Why the run is stopped (stop).")


class CtlReply(BaseModel):
    """world -> operator: the run's clock after the command."""

    model_config = _WIRE
    kind: Literal["ctl_reply"] = "ctl_reply"
    ok: bool = Field(description="The command was applied.")
    message: str = Field("", max_length=1000, description="What was done, or why not.")
    run_id: str
    tick: Tick
    t: Finite
    ticks: Tick = Field(description="The run's last tick.")
    state: Literal["waiting", "running", "paused", "stopped"]
    rate: Finite = Field(description="Real-time factor in force (0: as fast as possible).")
    alive: list[str] = Field(description="The agents whose liveliness token the world sees.")


Message = Annotated[SensorMsg | CommandMsg | NoCommandMsg | StateMsg | ControlMsg,
                    Field(discriminator="kind")]


class AnswerMsg(RootModel[Annotated[CommandMsg | NoCommandMsg, Field(discriminator="kind")]]):
    """What an agent may put on its command key: its command, or why it has none."""

    model_config = ConfigDict(frozen=True)



WIRE_MESSAGES: tuple[type[BaseModel], ...] = (
    SensorMsg, CommandMsg, NoCommandMsg, HostSensorMsg, HostCommandMsg, StateMsg, EventMsg,
    ControlMsg, CtlMsg, CtlReply)


def wire_json_schema() -> dict[str, object]:
    """The JSON Schema of every message on the bus (`tether schema --wire`), by name."""
    from pydantic.json_schema import models_json_schema

    _, defs = models_json_schema([(m, "validation") for m in WIRE_MESSAGES],
                                 title="Tether wire messages (msgpack)")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **defs}
