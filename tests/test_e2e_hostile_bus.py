"""A hostile peer floods every key of a real distributed run with garbage: the run's
result is the in-process one bit for bit, and the world counts and records the drops.

The rogue is a separate process (a zenoh session in the pytest process would make
later tests unable to fork their services); its garbage is drawn here from a seeded
generator and checked to be invalid (or stamped with a tick the run never reaches,
or one it has passed) before it is sent. Valid messages from a rogue are an access
control matter (tether_bus.security), not malformed traffic.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest
import yaml
from pydantic import BaseModel

from proctools import kill_all, leftovers
from runkit import ROOT, assert_made_as_asked, assert_same_trajectory
from scenkit import paper
from tether_bus.codec import decode, pack
from tether_core.errors import WireError
from tether_orchestrator.starters import free_port
from tether_schemas.wire import CommandMsg, ControlMsg, EventMsg, SensorMsg, StateMsg

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]
AGENTS = ["r0", "r1", "r2", "r3"]
TICKS = 40
FAR = 10**6  # a tick the run never reaches
RECEIVERS: dict[str, type[BaseModel]] = {"control": ControlMsg, "events": EventMsg,
                                         "state": StateMsg, "sensor": SensorMsg}
FIELDS = ["kind", "tick", "t", "control", "phi", "reason", "pose", "agent_ids", "metrics",
          "neighbor_ids", "neighbor_rel", "boundary", "heading", "position", "agents"]

ROGUE = r'''
import json, sys, threading, time
import msgpack, zenoh
from tether_core.errors import WireError
from tether_bus.codec import decode, pack
from tether_bus.config import ZenohOptions, open_session
from tether_schemas.wire import SensorMsg, StateMsg

endpoint, plan_file, stats_file, agents, stop_tick = sys.argv[1:6]
agents, stop_tick = agents.split(","), int(stop_tick)
plan = msgpack.unpackb(open(plan_file, "rb").read())
seen = {}
changed = threading.Condition()

def on_state(sample):
    run = str(sample.key_expr).split("/")[1]
    try:
        tick = decode(sample.payload.to_bytes(), StateMsg).tick
    except WireError:
        return
    with changed:
        seen[run] = max(seen.get(run, 0), tick)
        changed.notify_all()

readings = {}  # agent -> its last few real readings (tick, payload), to replay

def on_sensor(sample):
    payload = sample.payload.to_bytes()
    try:
        tick = decode(payload, SensorMsg).tick
    except WireError:
        return
    with changed:
        last = readings.setdefault(str(sample.key_expr).split("/")[3], [])
        last.append((tick, payload))
        del last[:-4]

sent = command = replayed = 0
with open_session(ZenohOptions(listen=(endpoint,))) as s, \
        s.declare_subscriber("tether/*/world/state", on_state,
                             allowed_origin=zenoh.Locality.REMOTE):  # not our own garbage
    with changed:
        changed.wait_for(lambda: seen, 60)
    run = next(iter(seen))
    tokens = [s.liveliness().declare_token(f"tether/{run}/{k}")
              for k in ("alive/agent/intruder", "alive/nobody/x", "alive/agent/r0/extra")]
    sensors = s.declare_subscriber(f"tether/{run}/agents/*/sensor", on_sensor,
                                   allowed_origin=zenoh.Locality.REMOTE)
    pubs = {}
    end, tick = time.monotonic() + 60, -2
    while time.monotonic() < end and sent < 20000:
        # A round every other tick: a flood the world digests within the run on 2 cores.
        with changed:
            changed.wait_for(lambda: seen[run] >= tick + 2, 10)
        tick = seen[run]
        if tick >= stop_tick:
            break
        rows = [(k, p, c) for k, p, c in plan]
        if tick >= 2:  # passed ticks: stale by the time they land
            rows += [(f"agents/{a}/command", pack({"kind": "command", "tick": tick - 2,
                      "control": [0.1, 0.2], "phi": 0.5}), True) for a in agents]
        with changed:  # real readings of passed ticks, replayed to their agents
            old = [(a, p) for a, last in readings.items() for t, p in last if t <= tick - 2]
        rows += [(f"agents/{a}/sensor", p, False) for a, p in old]
        replayed += len(old)
        for key, payload, counts in rows:
            key = f"tether/{run}/{key}"
            if key not in pubs:
                pubs[key] = s.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK)
            pubs[key].put(payload)
            sent += 1
            command += counts
    # Last, on the same link: once the world records this one, it has seen all the others.
    s.put(f"tether/{run}/agents/zz-marker/command", b"end",
          congestion_control=zenoh.CongestionControl.BLOCK)
    sent += 1
    command += 1
    for t in tokens:
        t.undeclare()
    json.dump({"run": run, "sent": sent, "command": command, "last": seen[run],
               "replayed": replayed},
              open(stats_file, "w"))
'''


def junk(rng: random.Random, depth: int = 0) -> object:
    """A random msgpack value: NaN, inf, huge ints, bytes, extension types, nesting."""
    pick = rng.randrange(12 if depth < 4 else 8)
    return [
        lambda: None, lambda: rng.random() < 0.5, lambda: rng.choice([-1, 0, 2**63, 2**64 - 1]),
        lambda: rng.choice([math.nan, math.inf, -math.inf, -0.0, 1e308, rng.gauss(0, 1)]),
        lambda: rng.choice([*FIELDS, "command", "state", "stop", "start", "", "\x00"]),
        lambda: rng.randbytes(rng.randrange(8)), lambda: msgpack.ExtType(3, b"x"),
        lambda: rng.randrange(-10, 10),
        lambda: [junk(rng, depth + 1) for _ in range(rng.randrange(4))],
        lambda: [rng.choice([0.0, math.nan, 1.0]) for _ in range(rng.randrange(1, 4))],
        lambda: {rng.choice(FIELDS): junk(rng, depth + 1) for _ in range(rng.randrange(1, 6))},
        lambda: {"kind": rng.choice(["command", "sensor", "state", "stop", "start", "x"]),
                 "tick": rng.choice([-1, 1, FAR, "1"]),
                 rng.choice(FIELDS): junk(rng, depth + 1)},
    ][pick]()


def garbage(rng: random.Random, model: type, n: int) -> list[bytes]:
    """n payloads that ``model`` refuses: random bytes and random msgpack structures."""
    out: list[bytes] = []
    while len(out) < n:
        raw = rng.randbytes(rng.randrange(40)) if rng.random() < 0.3 else msgpack.packb(
            junk(rng), use_bin_type=True)
        try:
            decode(raw, model)
        except WireError:
            out.append(raw)
    return out


def plan(seed: int) -> list[tuple[str, bytes, bool]]:
    """(key under tether/{run}/, payload, whether the world counts it as a drop)."""
    rng = random.Random(seed)
    rows: list[tuple[str, bytes, bool]] = []
    cmd = {"kind": "command", "tick": FAR, "control": [0.1, 0.2], "phi": 0.5}
    bad_commands = [pack(cmd), pack({**cmd, "tick": 10**9}), pack({**cmd, "tick": -1}),
                    pack({**cmd, "control": [math.nan, 0.0]}), pack({**cmd, "phi": math.inf}),
                    pack({**cmd, "control": [1.0, 2.0, 3.0]}), pack({**cmd, "kind": "state"}),
                    pack({**cmd, "extra": 1}), pack({**cmd, "tick": 1.5}), b""]
    for agent in AGENTS:
        for payload in bad_commands + garbage(rng, CommandMsg, 30):
            rows.append((f"agents/{agent}/command", payload, True))
        for payload in [*garbage(rng, SensorMsg, 5), pack({"kind": "sensor", "tick": 1})]:
            rows.append((f"agents/{agent}/sensor", payload, False))
    valid_now = pack({**cmd, "tick": 5})  # valid, but from no agent of the run
    for key in ("agents/intruder/command", "agents/r9/command", "agents/*/command",
                "agents/r0/x/command"):
        rows += [(key, valid_now, True), (key, bad_commands[3], True)]
    for key, model in (("world/control", ControlMsg), ("world/events", EventMsg),
                       ("world/state", StateMsg)):
        rows += [(key, p, key != "world/state") for p in garbage(rng, model, 10)]
    rows += [("world/control", pack(m), True) for m in (
        {"kind": "pause"}, {"kind": "stop", "reason": 5}, {"kind": "start", "extra": 1},
        {"kind": "stop", "reason": ["x"]})]  # (bytes would do as a reason: b"x" is "x")
    rows += [("world/events", pack(m), True) for m in (
        {"kind": "rogue", "tick": 0, "blob": b"\x00"}, {"kind": "rogue", "tick": -1},
        {"kind": "rogue", "tick": 0, "ext": msgpack.ExtType(1, b"")})]
    rows.append(("world/events", b"\x83\xa4kind\xa5rogue\xa4tick\x00\xa1d" + b"\x91" * 900
                 + b"\xc0", True))
    rows += [(k, b"\xff garbage", False) for k in (
        "alive/agent/r0", "alive/world/world", "world/history", "hosts/h0/command",
        "hosts/h0/sensor")]
    rows.append(("**", b"\xc1", True))  # every subscriber of the run, the world's too
    for key, payload, _ in rows:  # nothing here is a message its receiver may accept
        receiver = RECEIVERS.get(key.rsplit("/", 1)[-1], CommandMsg)
        try:
            msg = decode(payload, receiver)
        except WireError:
            continue
        assert isinstance(msg, CommandMsg), (key, msg)
        assert msg.tick >= FAR or key.split("/")[1] not in AGENTS or "/x/" in key, (key, msg)
    return rows


def test_garbage_on_every_key_changes_nothing(tmp_path: Path) -> None:
    doc = paper("unicycle_rendezvous", TICKS * 0.1, agents=len(AGENTS),
                realtime=2.0)  # ~2 s of wall time to flood
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    (tmp_path / "plan.msgpack").write_bytes(msgpack.packb(plan(seed=6), use_bin_type=True))
    (tmp_path / "rogue.py").write_text(ROGUE)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stats = tmp_path / "stats.json"
    rogue = subprocess.Popen([sys.executable, str(tmp_path / "rogue.py"), endpoint,
                              str(tmp_path / "plan.msgpack"), str(stats), ",".join(AGENTS),
                              str(TICKS // 2)], cwd=ROOT)
    out = tmp_path / "run"
    try:
        run = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", str(scenario),
                              "--out", str(out), "-q", "-e", endpoint], cwd=ROOT,
                             capture_output=True, text=True, timeout=180)
        assert rogue.wait(timeout=60) == 0
    finally:
        kill_all([rogue.pid] if rogue.poll() is None else [])
    assert run.returncode == 0, run.stderr
    sent = json.loads(stats.read_text())
    assert sent["command"] >= 1000 and sent["sent"] > sent["command"], sent
    assert sent["replayed"] >= 20, sent

    assert_made_as_asked(out, doc, "-e", endpoint)
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["missed_deadlines"] == 0
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    drops = [e for e in events if e["kind"] == "command_dropped"]
    marker = f"tether/{sent['run']}/agents/zz-marker/command"
    assert [e["reason"] for e in drops if e["key"] == marker] == ["unknown_agent"], \
        f"the world did not get through the flood before the end of the run: {sent}, {metrics}"
    # Every sample the rogue put on a command key was dropped and counted...
    assert metrics["commands_dropped"] >= sent["command"]
    # ...and recorded: one command_dropped event per key, reason and tick, adding up.
    assert sum(e["count"] for e in drops) == metrics["commands_dropped"]
    assert {e["reason"] for e in drops} >= {"malformed", "stale_tick", "future_tick",
                                            "unknown_agent"}
    prefix = f"tether/{sent['run']}/"
    assert {prefix + k for k in ("**", "world/control", "world/events")} <= {
        e["key"] for e in drops}
    assert not [e for e in events if e["kind"] == "rogue"]  # no forged event got in
    assert not [e for e in events if e.get("agent") == "intruder"]  # nor its token
    # No service crashed or complained in a traceback (zenoh prints callback errors).
    logs = [run.stderr, *(p.read_text() for p in (out / "logs").glob("*"))] \
        if (out / "logs").exists() else [run.stderr]
    assert not [text for text in logs if "Traceback" in text or "callback error" in text]
    assert leftovers(tmp_path) == []
