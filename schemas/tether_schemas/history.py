"""The world's history on ``world/history``: past states and events for a recorder that
(re)joins a run late (a queryable, not a publication).

A query's selector parameters choose what it asks for:

- ``from=A;to=B``: the states of ticks A..B (B inclusive, optional: up to the newest);
- ``events=OFFSET``: the recorded events from byte OFFSET of the world's event log
  (start with 0; each answer says where to go on).

The world answers with one or more :class:`HistoryMsg` replies (chunks of a few MB:
a run of 10,000 agents never becomes one giant message) and caps one query's answer
(``more`` then says "ask again from where this ended"). States travel as raw float64
arrays, not lists of numbers: packing them costs the world a copy, not a loop.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from tether_schemas.wire import EventMsg


class HistoryMsg(BaseModel):
    """One reply to a history query: ``count`` consecutive states from ``first``, or events."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    kind: Literal["history"] = "history"
    latest: int = Field(ge=-1, description="The newest tick the world holds (-1: none yet).")
    more: bool = Field(False, description="The answer was cut at the world's cap: ask again "
                                          "from the tick (or offset) after this one's last.")
    first: int = Field(0, ge=0, description="Tick of the first state in this reply.")
    count: int = Field(0, ge=0, description="States in this reply (0 for events).")
    agents: int = Field(0, ge=0, description="N, the agents per state, in scenario order.")
    t: list[float] = Field(default_factory=list, description="Simulated time of each state (s).")
    pose: bytes = Field(b"", description="(count, N, 3) float64, little-endian: x, y, theta.")
    control: bytes = Field(b"", description="(count, N, 2) float64: the commands that led to "
                                            "each state (NaN for state 0).")
    phi: bytes = Field(b"", description="(count, N) float64: phi_i with those commands "
                                        "(NaN for state 0).")
    metrics: dict[str, list[float | None]] = Field(
        default_factory=dict, description="Per-tick metric series: name -> count values.")
    events: list[EventMsg] = Field(default_factory=list,
                                   description="Recorded events, in the order recorded.")
    events_next: int = Field(0, ge=0, description="Byte offset of the world's event log "
                                                  "after these events: ask from here next.")

    @model_validator(mode="after")
    def _sizes(self) -> HistoryMsg:
        per_state = {"pose": 3, "control": 2, "phi": 1}
        for name, width in per_state.items():
            got, need = len(getattr(self, name)), 8 * width * self.count * self.agents
            if got != need:
                raise ValueError(f"{name} has {got} bytes; {self.count} states of "
                                 f"{self.agents} agents need {need}")
        if len(self.t) != self.count or any(len(v) != self.count for v in self.metrics.values()):
            raise ValueError(f"t and every metric series need {self.count} values")
        return self


def history_message(**fields: Any) -> dict[str, Any]:
    """The wire form (a plain dict for tether_bus.codec.pack) with every field present."""
    return {"kind": "history", "latest": -1, "more": False, "first": 0, "count": 0, "agents": 0,
            "t": [], "pose": b"", "control": b"", "phi": b"", "metrics": {}, "events": [],
            "events_next": 0} | fields
