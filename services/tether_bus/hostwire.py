"""The batched wire mode (``--wire per-host``): one reading message per agent host and
tick, one command message back, arrays as raw little-endian bytes.

A host's message holds only its own agents' readings (row r is agent
``agents[r]``'s, nothing else), so each agent still sees only what its own
sensor sees; the batch only saves the per-message cost of the bus and of
msgpack/pydantic on thousands of small messages. The bytes are the float64s
of the world's arrays, so nothing is rounded.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tether_core.errors import WireError
from tether_core.reading import BatchReading
from tether_schemas.wire import HostCommandMsg, HostSensorMsg

_I8 = np.dtype("<i8")
_F8 = np.dtype("<f8")


def host_sensor_message(b: BatchReading) -> dict[str, Any]:
    return {
        "kind": "host_sensor", "tick": b.tick, "t": b.t,
        "agents": _bytes(b.agents, _I8), "starts": _bytes(b.starts, _I8),
        "neighbor": _bytes(b.neighbor, _I8), "neighbor_rel": _bytes(b.neighbor_rel, _F8),
        "neighbor_heading": _bytes(b.neighbor_heading, _F8),
        "obstacle_starts": _bytes(b.obstacle_starts, _I8),
        "obstacle_rel": _bytes(b.obstacle_rel, _F8), "boundary": _bytes(b.boundary, _F8),
        "heading": _bytes(b.heading, _F8), "informed": _bytes(b.informed, np.dtype("u1")),
        "position": _bytes(b.position, _F8),
    }


def batch_from(msg: HostSensorMsg, n_agents: int) -> BatchReading:
    """The reading batch of a host message, checked: any inconsistency is a WireError."""
    agents = _array(msg.agents, _I8, "agents")
    n = len(agents)
    starts = _array(msg.starts, _I8, "starts", (n + 1,))
    ostarts = _array(msg.obstacle_starts, _I8, "obstacle_starts", (n + 1,))
    neighbor = _array(msg.neighbor, _I8, "neighbor")
    obstacle_rel = _array(msg.obstacle_rel, _F8, "obstacle_rel")
    if obstacle_rel.size % 2:
        raise WireError("not a HostSensorMsg: obstacle_rel is not (rows, 2) float64")
    obstacle_rel = obstacle_rel.reshape(-1, 2)
    e, m = len(neighbor), len(obstacle_rel)
    for name, s, total in (("starts", starts, e), ("obstacle_starts", ostarts, m)):
        if s[0] != 0 or s[-1] != total or np.any(np.diff(s) < 0):
            raise WireError(f"not a HostSensorMsg: {name} do not partition the rows")
    if n and (np.any(np.diff(agents) <= 0) or agents[0] < 0 or agents[-1] >= n_agents):
        raise WireError("not a HostSensorMsg: agents are not ascending scenario indices")
    if e and (neighbor.min() < 0 or neighbor.max() >= n_agents):
        raise WireError("not a HostSensorMsg: a neighbour index is out of range")
    informed = _array(msg.informed, np.dtype("u1"), "informed", (n,)).astype(bool)
    values = {"neighbor_rel": _array(msg.neighbor_rel, _F8, "neighbor_rel", (e, 2)),
              "neighbor_heading": _array(msg.neighbor_heading, _F8, "neighbor_heading", (e,)),
              "obstacle_rel": obstacle_rel,
              "boundary": _array(msg.boundary, _F8, "boundary", (n, 2)),
              "heading": _array(msg.heading, _F8, "heading", (n,)),
              "position": _array(msg.position, _F8, "position", (n, 2))}
    for name, a in values.items():  # as SensorMsg's: NaN would poison a controller's memory
        if not np.all(np.isfinite(a)):
            raise WireError(f"not a HostSensorMsg: {name} is not finite")
    return BatchReading(
        tick=msg.tick, t=msg.t, agents=agents.astype(np.intp), starts=starts.astype(np.intp),
        neighbor=neighbor.astype(np.intp), obstacle_starts=ostarts.astype(np.intp),
        informed=informed, **values,
    )


def host_command_message(tick: int, agents: np.ndarray, control: np.ndarray, phi: np.ndarray,
                         failed: Sequence[tuple[int, str, str]] = ()) -> dict[str, Any]:
    """The host's commands; ``failed``: (agent index, reason, error) of its agents that
    answered without one (as agentwire's ``no_command``)."""
    return {"kind": "host_command", "tick": tick, "agents": _bytes(agents, _I8),
            "control": _bytes(control, _F8), "phi": _bytes(phi, _F8),
            "failed": [{"agent": k, "reason": r, "error": e[:500]} for k, r, e in failed]}


def commands_from(msg: HostCommandMsg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agents, control (n, 2), phi (n,)) of a host's answer, checked (finite controls)."""
    agents = _array(msg.agents, _I8, "agents")
    n = len(agents)
    control = _array(msg.control, _F8, "control", (n, 2))
    phi = _array(msg.phi, _F8, "phi", (n,))
    if not (np.all(np.isfinite(control)) and np.all(np.isfinite(phi))):
        raise WireError("not a HostCommandMsg: a control or phi is not finite")
    return agents, control, phi


def _bytes(a: np.ndarray, dtype: np.dtype[Any]) -> bytes:
    return np.ascontiguousarray(a, dtype=dtype).tobytes()


def _array(blob: bytes, dtype: np.dtype[Any], name: str,
           shape: tuple[int, ...] | None = None) -> np.ndarray:
    if len(blob) % dtype.itemsize:
        raise WireError(f"not a host message: {name} is not a whole number of {dtype}")
    a = np.frombuffer(blob, dtype=dtype)
    if shape is not None:
        if a.size != int(np.prod(shape)):
            raise WireError(f"not a host message: {name} has {a.size} values, "
                            f"expected {int(np.prod(shape))}")
        a = a.reshape(shape)
    return a.astype(dtype.newbyteorder("="), copy=False)
