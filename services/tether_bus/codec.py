"""msgpack framing of the wire messages, and validation at the receiving edge.

Receivers call :func:`decode`, which turns any malformed payload into a
:class:`WireError` rather than an exception from msgpack or pydantic. The
messages of each wire mode are encoded and decoded in one module each:
tether_bus.agentwire (one message per agent) and tether_bus.hostwire (one per
agent host).
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
from pydantic import BaseModel, ValidationError

from tether_core.errors import TetherError
from tether_schemas.wire import MAX_TICK

M = TypeVar("M", bound=BaseModel)

# A sensor message for 10,000 neighbours is ~0.5 MB; nothing legitimate is bigger.
MAX_PAYLOAD = 16 * 1024 * 1024


class WireError(TetherError):
    """A payload that is not a valid message of the expected kind."""


def pack(message: dict[str, Any]) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def unpack(payload: bytes) -> Any:
    """The payload's msgpack value, or None if it is too big or not msgpack (for the fast
    readers, whose slow way through :func:`decode` then names the fault)."""
    if len(payload) > MAX_PAYLOAD:
        return None
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # msgpack raises many types on garbage
        return None


def decode(payload: bytes, model: type[M]) -> M:
    """Unpack and validate one message; any fault becomes a WireError naming it."""
    if len(payload) > MAX_PAYLOAD:
        raise WireError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises many types on garbage
        raise WireError(f"not msgpack: {type(exc).__name__}") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        raise WireError(f"not a {model.__name__}: {where}: {first['msg']}") from None


def tick_of_state(payload: bytes) -> int | None:
    """Just the tick of a StateMsg payload (None if it is not one): for those that only
    follow the clock, and would otherwise validate every pose of every tick."""
    d = unpack(payload)
    tick = d.get("tick") if type(d) is dict and d.get("kind") == "state" else None
    return tick if type(tick) is int and 0 <= tick <= MAX_TICK else None
