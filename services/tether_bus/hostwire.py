"""The batched wire mode (``--wire per-host``): one reading message per agent host and
tick, one command message back, arrays as raw little-endian bytes.

A host's message holds only its own agents' readings (row r is agent
``agents[r]``'s, nothing else), so each agent still sees only what its own
sensor sees; the batch only saves the per-message cost of the bus and of
msgpack/pydantic on thousands of small messages. The bytes are the float64s
of the world's arrays, so nothing is rounded.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from tether_core.errors import WireError
from tether_core.reading import BatchReading
from tether_schemas.wire import HostCommandMsg, HostSensorMsg

_I8 = np.dtype("<i8")
_F8 = np.dtype("<f8")


def host_sensor_message(b: BatchReading) -> dict[str, Any]:
    out = {
        "kind": "host_sensor", "tick": b.tick, "t": b.t,
        "agents": _bytes(b.agents, _I8), "starts": _bytes(b.starts, _I8),
        "neighbor": _bytes(b.neighbor, _I8), "neighbor_rel": _bytes(b.neighbor_rel, _F8),
        "neighbor_heading": _bytes(b.neighbor_heading, _F8),
        "obstacle_starts": _bytes(b.obstacle_starts, _I8),
        "obstacle_rel": _bytes(b.obstacle_rel, _F8), "boundary": _bytes(b.boundary, _F8),
        "heading": _bytes(b.heading, _F8), "informed": _bytes(b.informed, np.dtype("u1")),
        "position": _bytes(b.position, _F8),
    }
    if b.own is not None:
        out.update(own_names=list(b.own_names), own=_bytes(b.own, _F8))
    if b.message_starts is not None and b.message_sender is not None:
        offsets, blob = _joined(b.message_payloads)
        out.update(message_starts=_bytes(b.message_starts, _I8),
                   message_sender=_bytes(b.message_sender, _I8),
                   message_offsets=_bytes(offsets, _I8), message_blob=blob)
    return out


def _joined(payloads: Sequence[bytes]) -> tuple[np.ndarray, bytes]:
    """Byte strings end to end, and where each starts (and the last ends)."""
    offsets = np.zeros(len(payloads) + 1, dtype=np.int64)
    np.cumsum([len(p) for p in payloads], out=offsets[1:])
    return offsets, b"".join(payloads)


def _split(offsets: np.ndarray, blob: bytes, name: str) -> tuple[bytes, ...]:
    """:func:`_joined` undone, checked."""
    if len(offsets) == 0 or offsets[0] != 0 or offsets[-1] != len(blob) or np.any(
            np.diff(offsets) < 0):
        raise WireError(f"not a host message: {name} offsets do not cover the blob")
    bounds = offsets.tolist()
    return tuple(blob[a:b] for a, b in itertools.pairwise(bounds))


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
    batch = BatchReading(
        tick=msg.tick, t=msg.t, agents=agents.astype(np.intp), starts=starts.astype(np.intp),
        neighbor=neighbor.astype(np.intp), obstacle_starts=ostarts.astype(np.intp),
        informed=informed, neighbor_rel=values["neighbor_rel"],
        neighbor_heading=values["neighbor_heading"], obstacle_rel=values["obstacle_rel"],
        boundary=values["boundary"], heading=values["heading"], position=values["position"],
    )
    if msg.own_names or msg.own:
        own = _array(msg.own, _F8, "own", (n, len(msg.own_names)))
        if np.any(np.isinf(own)):  # NaN is a row whose plant has no such state
            raise WireError("not a HostSensorMsg: own is not finite")
        if len(set(msg.own_names)) != len(msg.own_names):
            raise WireError("not a HostSensorMsg: own_names names a state twice")
        batch = batch.with_own(tuple(msg.own_names), own)
    if not msg.message_starts:
        return batch
    mstarts = _array(msg.message_starts, _I8, "message_starts", (n + 1,))
    sender = _array(msg.message_sender, _I8, "message_sender")
    if mstarts[0] != 0 or mstarts[-1] != len(sender) or np.any(np.diff(mstarts) < 0):
        raise WireError("not a HostSensorMsg: message_starts do not partition the messages")
    if len(sender) and (sender.min() < 0 or sender.max() >= n_agents):
        raise WireError("not a HostSensorMsg: a message's sender index is out of range")
    payloads = _split(_array(msg.message_offsets, _I8, "message_offsets", (len(sender) + 1,)),
                      msg.message_blob, "message")
    return batch.with_messages(mstarts.astype(np.intp), sender.astype(np.intp), payloads)


def host_command_message(tick: int, agents: np.ndarray, control: np.ndarray, phi: np.ndarray,
                         failed: Sequence[tuple[int, str, str]] = (),
                         messages: dict[int, bytes] | None = None,
                         message_errors: dict[int, str] | None = None) -> dict[str, Any]:
    """The host's commands; ``failed``: (agent index, reason, error) of its agents that
    answered without one (as agentwire's ``no_command``); ``messages``: the packed
    neighbour messages of those that send one, ``message_errors`` why others could not."""
    out: dict[str, Any] = {
        "kind": "host_command", "tick": tick, "agents": _bytes(agents, _I8),
        "control": _bytes(control, _F8), "phi": _bytes(phi, _F8),
        "failed": [{"agent": k, "reason": r, "error": e[:500]} for k, r, e in failed]}
    if messages:
        senders = sorted(messages)
        offsets, blob = _joined([messages[k] for k in senders])
        out.update(message_agents=_bytes(np.array(senders), _I8),
                   message_offsets=_bytes(offsets, _I8), message_blob=blob)
    if message_errors:
        out["message_errors"] = [{"agent": k, "error": e[:500]}
                                 for k, e in sorted(message_errors.items())]
    return out


def messages_from(msg: HostCommandMsg) -> dict[int, bytes]:
    """The packed neighbour messages of a host's answer, by agent (checked framing; each
    message is checked as a msgpack value by the world before it is routed)."""
    if not msg.message_agents:
        return {}
    agents = _array(msg.message_agents, _I8, "message_agents")
    payloads = _split(_array(msg.message_offsets, _I8, "message_offsets", (len(agents) + 1,)),
                      msg.message_blob, "message")
    out = dict(zip(agents.tolist(), payloads, strict=True))
    if len(out) != len(agents):
        raise WireError("not a HostCommandMsg: an agent sends two messages")
    return out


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
