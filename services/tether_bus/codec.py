"""msgpack framing of the wire messages, and validation at the receiving edge.

Receivers call :func:`decode`, which turns any malformed payload into a
:class:`WireError` rather than an exception from msgpack or pydantic. The
messages of each wire mode are encoded and decoded in one module each:
tether_bus.agentwire (one message per agent) and tether_bus.hostwire (one per
agent host).
"""

from __future__ import annotations

import functools
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

from tether_core.errors import WireError
from tether_schemas.wire import MAX_TICK

M = TypeVar("M", bound=BaseModel)

# A sensor message for 10,000 neighbours is ~0.5 MB; nothing legitimate is bigger.
MAX_PAYLOAD = 16 * 1024 * 1024


def pack(message: Any) -> bytes:
    packed: bytes = msgpack.packb(message, use_bin_type=True)
    return packed


def pack_arrays(message: dict[str, Any]) -> bytes:
    """:func:`pack` of ``message`` with its numpy values as lists, the same bytes, but the
    1-D and 2-D float arrays and the 2-D arrays of non-negative integers (a state's
    message links) written straight from their memory: no Python number per value (a
    10,000-agent state holds 50,000 floats, a 1000-agent one with messages 40,000 link
    ends)."""
    parts = [_header(len(message), 0x80, b"\xde", b"\xdf")]
    for key, value in message.items():
        parts.append(pack(key))
        if not isinstance(value, np.ndarray):
            parts.append(pack(value))
        elif value.dtype.kind in "iu":
            parts.append(_index_array(value))
        else:
            parts.append(_float_array(value))
    return b"".join(parts)


def _header(n: int, fix: int, two: bytes, four: bytes) -> bytes:
    """A msgpack map or array header for ``n`` items (fix form below 16)."""
    if n < 16:
        return bytes([fix | n])
    return two + n.to_bytes(2, "big") if n < 1 << 16 else four + n.to_bytes(4, "big")


def _array_header(n: int) -> bytes:
    return _header(n, 0x90, b"\xdc", b"\xdd")


def _index_array(a: np.ndarray) -> bytes:
    """msgpack of ``a.tolist()`` for a 2-D array of integers in [0, 2**32): each row a
    fixarray, each value in msgpack's shortest form (fixint, uint 8, 16 or 32)."""
    if a.ndim != 2 or not 0 < a.shape[1] < 16 or not len(a) or a.min() < 0 \
            or a.max() >= 1 << 32:
        return pack(a.tolist())
    rows, width = a.shape
    v = a.astype(np.uint32)  # native for the comparisons, big-endian for the bytes
    over_8, over_16 = v >= 256, v >= 1 << 16
    cells = np.empty((rows, width, 5), dtype=np.uint8)
    cells[:, :, 1:] = v.astype(">u4").reshape(rows, width, 1).view(np.uint8)
    cells[:, :, 0] = 0xCC + over_8 + over_16  # uint 8, 16, 32: 0xcc, 0xcd, 0xce
    keep = np.empty((rows, width, 5), dtype=bool)
    keep[:, :, 0] = v >= 128
    keep[:, :, 1] = keep[:, :, 2] = over_16
    keep[:, :, 3] = over_8
    keep[:, :, 4] = True
    full = np.empty((rows, 1 + 5 * width), dtype=np.uint8)
    full[:, 0] = 0x90 | width
    full[:, 1:] = cells.reshape(rows, 5 * width)
    mask = np.empty((rows, 1 + 5 * width), dtype=bool)
    mask[:, 0] = True
    mask[:, 1:] = keep.reshape(rows, 5 * width)
    return _array_header(rows) + full[mask].tobytes()


def _float_array(a: np.ndarray) -> bytes:
    """msgpack of ``a.tolist()``: each value a float 64 (0xcb, then big-endian)."""
    if a.ndim not in (1, 2) or a.dtype != np.float64 or a.shape[-1] == 0:
        return pack(a.tolist())
    rows, width = (1, len(a)) if a.ndim == 1 else a.shape
    cells = np.empty((rows, width, 9), dtype=np.uint8)
    cells[:, :, 0] = 0xCB
    cells[:, :, 1:] = np.ascontiguousarray(a, dtype=">f8").reshape(rows, width, 1).view(
        np.uint8)
    if a.ndim == 1:
        return _array_header(width) + cells.tobytes()
    row = np.frombuffer(_array_header(width), dtype=np.uint8)
    out = np.empty((rows, len(row) + 9 * width), dtype=np.uint8)
    out[:, :len(row)] = row
    out[:, len(row):] = cells.reshape(rows, 9 * width)
    return _array_header(rows) + out.tobytes()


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
    follow the clock, and would otherwise decode every pose (and every message link) of
    every tick. The world writes ``kind`` and ``tick`` first, so only the map's first
    entries are read; a state written otherwise is decoded whole."""
    if len(payload) > MAX_PAYLOAD:
        return None
    try:
        head = msgpack.Unpacker(raw=False, strict_map_key=True)
        head.feed(payload[:64])
        fields = {}
        for _ in range(min(2, head.read_map_header())):
            key = head.unpack()
            fields[key] = head.unpack()
    except Exception:  # not a map, or its first entries are not within 64 bytes
        fields = {}
    if "kind" not in fields or "tick" not in fields:
        d = unpack(payload)
        fields = d if type(d) is dict else {}
    tick = fields.get("tick") if fields.get("kind") == "state" else None
    return tick if type(tick) is int and 0 <= tick <= MAX_TICK else None


# -- neighbour messages: a msgpack value of the sender's, routed as bytes ----------------


def pack_message(value: Any, limit: int) -> bytes:
    """A controller's message as the bytes the world routes; ValueError saying why not: a
    value msgpack cannot carry (numpy scalars, sets, objects), a map with a key that is
    not a string, or more than ``limit`` bytes packed."""
    try:
        packed: bytes = msgpack.packb(value, use_bin_type=True, strict_types=False)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"not a msgpack value: {exc} (None, bool, int, float, str, bytes, "
                         "lists and maps with str keys; use float() on a numpy number)") from None
    _check_keys(value)
    if len(packed) > limit:
        raise ValueError(f"{len(packed)} bytes packed, more than network.max_message_bytes "
                         f"{limit}")
    return packed


def unpack_message(packed: bytes) -> Any:
    """A routed message as its recipient's own copy of the sender's value."""
    return msgpack.unpackb(packed, raw=False, strict_map_key=True)


def _check_keys(value: Any) -> None:
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise ValueError("a map key is not a string (maps need str keys)")
            todo.extend(v.values())
        elif isinstance(v, list | tuple):
            todo.extend(v)


def pack_with_raw(message: dict[str, Any], raw: dict[str, bytes]) -> bytes:
    """:func:`pack` of ``message`` with more entries whose values are packed already (a
    map of routed messages, say): no decoding and packing again on the way. One packb of
    ``message`` (a call per field costs more than the packing), its map header redone."""
    body = pack(message)
    first = body[0]
    skip = 1 if 0x80 <= first <= 0x8F else 3 if first == 0xDE else 5
    parts = [_header(len(message) + len(raw), 0x80, b"\xde", b"\xdf"), body[skip:]]
    for k, v in raw.items():
        parts += (_packed_str(k), v)
    return b"".join(parts)


def raw_map(items: dict[str, bytes]) -> bytes:
    """A msgpack map of values packed already (keys: str)."""
    parts = [_header(len(items), 0x80, b"\xde", b"\xdf")]
    for k, v in items.items():
        parts += (_packed_str(k), v)
    return b"".join(parts)


@functools.lru_cache(maxsize=1 << 16)
def _packed_str(key: str) -> bytes:
    """A map key as msgpack (agent ids and field names recur every tick)."""
    return pack(key)


def checked_message(packed: bytes, limit: int) -> bytes:
    """A message that came packed (an agent host's), checked as :func:`pack_message` checks
    a value: one msgpack value, maps with str keys, at most ``limit`` bytes; ValueError."""
    if len(packed) > limit:
        raise ValueError(f"{len(packed)} bytes packed, more than network.max_message_bytes "
                         f"{limit}")
    try:
        value = msgpack.unpackb(packed, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises many types on garbage
        raise ValueError(f"not one msgpack value: {type(exc).__name__}") from None
    if isinstance(value, dict | list):
        _check_keys(value)
    return packed
