"""The Foxglove app's side of the wire, for tests: a WebSocket client (the `websockets`
package) speaking the SDK's protocol ``foxglove.sdk.v1``, and Foxglove's own client
(@foxglove/ws-protocol under tests/foxglove_client/, run with node).

The Python client reads ``serverInfo`` and the advertised channels, subscribes, and decodes
the binary frames: message data (``u8 op=1 | u32 subscription | u64 log time ns | payload``),
time (``u8 op=2 | u64 ns``) and playback state (``u8 op=5 | u8 status | u64 time | f32 speed
| u8 did_seek | u32 n | request id``). Protobuf payloads are decoded with the descriptors the
server advertised (a FileDescriptorSet, base64) into protobuf messages; JSON as JSON.
"""

from __future__ import annotations

import asyncio
import base64
import json
import shutil
import struct
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from proctools import in_ci, require_module

websockets = require_module("websockets")
descriptor_pb2 = require_module("google.protobuf.descriptor_pb2")
descriptor_pool = require_module("google.protobuf.descriptor_pool")
message_factory = require_module("google.protobuf.message_factory")
foxglove_messages = require_module("foxglove.messages")

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE, OP_TIME, OP_PLAYBACK_STATE = 0x01, 0x02, 0x05
OP_PLAYBACK_CONTROL = 0x03  # client to server
PLAYBACK_STATUS = {0: "Playing", 1: "Paused", 2: "Buffering", 3: "Ended"}
NODE_CLIENT = Path(__file__).parent / "foxglove_client"


def protobuf_class(schema_name: str, descriptor_set: bytes) -> Any:
    """The message class of ``schema_name`` from a serialized FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:  # dependencies come first
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def foxglove_schema(schema_name: str) -> bytes:
    """Foxglove's own schema of ``foxglove.X``, as the SDK publishes it."""
    assert schema_name.startswith("foxglove."), schema_name
    cls = getattr(foxglove_messages, schema_name.removeprefix("foxglove."))
    data: bytes = cls.get_schema().data
    return data


@dataclass
class Received:
    """Everything one client got."""

    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id -> advertise entry
    messages: list[tuple[str, int, Any]] = field(default_factory=list)  # topic, log time, msg
    times: list[int] = field(default_factory=list)
    playback: list[dict[str, Any]] = field(default_factory=list)
    texts: list[dict[str, Any]] = field(default_factory=list)  # other JSON ops (status...)

    def of(self, topic: str) -> list[tuple[int, Any]]:
        return [(t, m) for top, t, m in self.messages if top == topic]


class Client:
    """One connection: ``async with Client(url) as c: await c.subscribe_all(); ...``."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.got = Received()
        self.ws: Any = None
        self.decoders: dict[int, Callable[[bytes], Any]] = {}
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id

    async def __aenter__(self) -> Client:
        self.ws = await websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None)
        assert self.ws.subprotocol == SUBPROTOCOL
        info = json.loads(await self.ws.recv())
        assert info["op"] == "serverInfo", info
        self.got.server_info = info
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.ws.close()

    def _advertised(self, channels: list[dict[str, Any]]) -> None:
        for ch in channels:
            self.got.channels[ch["id"]] = ch
            if ch["encoding"] == "json":
                self.decoders[ch["id"]] = json.loads
            else:
                assert ch["encoding"] == "protobuf", ch
                cls = protobuf_class(ch["schemaName"], base64.b64decode(ch["schema"]))
                self.decoders[ch["id"]] = cls.FromString

    async def subscribe_all(self, topics: set[str], timeout: float = 10.0) -> None:
        """Wait until ``topics`` are advertised, then subscribe to every channel."""
        async with asyncio.timeout(timeout):
            while not topics <= {c["topic"] for c in self.got.channels.values()}:
                await self._receive()
        subs = []
        for cid in self.got.channels:
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = cid
            subs.append({"id": sid, "channelId": cid})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def _receive(self) -> bool:
        """One frame, recorded; False when the server closed the connection."""
        try:
            raw = await self.ws.recv()
        except websockets.ConnectionClosed:
            return False
        if isinstance(raw, str):
            msg = json.loads(raw)
            if msg["op"] == "advertise":
                self._advertised(msg["channels"])
            else:
                self.got.texts.append(msg)
        elif raw[0] == OP_MESSAGE:
            sub, log_time = struct.unpack_from("<IQ", raw, 1)
            cid = self.subscriptions[sub]
            topic = self.got.channels[cid]["topic"]
            self.got.messages.append((topic, log_time, self.decoders[cid](raw[13:])))
        elif raw[0] == OP_TIME:
            self.got.times.append(struct.unpack_from("<Q", raw, 1)[0])
        elif raw[0] == OP_PLAYBACK_STATE:
            status, now, speed, seek, n = struct.unpack_from("<BQfBI", raw, 1)
            self.got.playback.append({"status": PLAYBACK_STATUS[status], "time": now,
                                      "speed": speed, "did_seek": bool(seek),
                                      "request_id": raw[19:19 + n].decode()})
        return True

    async def until(self, done: Callable[[Received], bool], timeout: float) -> None:
        """Receive until ``done`` holds (or the connection closed: then it must hold)."""
        async with asyncio.timeout(timeout):
            while not done(self.got):
                if not await self._receive():
                    assert done(self.got), "the server closed the connection first"
                    return

    async def until_closed(self, timeout: float) -> None:
        async with asyncio.timeout(timeout):
            while await self._receive():
                pass

    async def playback(self, command: str, speed: float = 1.0, seek_ns: int | None = None,
                       request_id: str = "r") -> None:
        """A playback-control request (op 3: u8 play 0 / pause 1, f32 speed, u8 seek?,
        u64 seek ns, u32 n, request id)."""
        rid = request_id.encode()
        await self.ws.send(struct.pack("<BBfBQI", OP_PLAYBACK_CONTROL, 0 if command == "play"
                                       else 1, speed, seek_ns is not None, seek_ns or 0,
                                       len(rid)) + rid)


def node_client_ready() -> bool:
    """Whether node and the pinned npm packages are there (`npm ci` in
    tests/foxglove_client; tests/run.sh does it); under CI they must be."""
    ok = shutil.which("node") is not None and (NODE_CLIENT / "node_modules").is_dir()
    if not ok and in_ci():
        raise AssertionError("CI must have node and tests/foxglove_client/node_modules "
                             "(cd tests/foxglove_client && npm ci)")
    return ok


def start_node_client(url: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen(["node", str(NODE_CLIENT / "client.js"), url, str(seconds)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def assert_poses(msg: Any, want: Any, what: str) -> None:
    """A decoded foxglove.PosesInFrame against (N, 3) poses of trajectory.npz: x and y bit
    for bit (doubles on the wire), the heading as the rotation about z whose components
    are exactly sin(theta / 2) and cos(theta / 2) of the run's float64 theta."""
    import math

    import numpy as np

    got = np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=np.float64)
    want = np.asarray(want, dtype=np.float64)
    assert got.shape == want[:, :2].shape, what
    assert got.tobytes() == np.ascontiguousarray(want[:, :2]).tobytes(), \
        f"{what}: positions differ from trajectory.npz"
    turns = [(p.orientation.z, p.orientation.w) for p in msg.poses]
    assert turns == [(math.sin(th / 2), math.cos(th / 2)) for th in want[:, 2].tolist()], \
        f"{what}: headings differ from trajectory.npz"
