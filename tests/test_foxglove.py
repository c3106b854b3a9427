"""Foxglove through its SDK, tested from the Foxglove app's side of the wire: a live run with
``--viewer foxglove`` followed by our WebSocket client (tests/foxkit.py) and by Foxglove's
own (@foxglove/ws-protocol's FoxgloveClient, with node), a viewer that joins mid-run, a
finished run served by ``tether view DIR --foxglove`` (play, pause, seek), and the clear
error without the SDK. The MCAP export is read back in tests/test_export.py."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml

from foxkit import (
    NODE_CLIENT,
    Client,
    Received,
    assert_poses,
    foxglove_schema,
    node_client_ready,
)
from proctools import kill_all, leftovers, wait_until
from runkit import ROOT, tether
from scenkit import paper
from tether_orchestrator.starters import free_port
from tether_recorder.foxglove.messages import METRICS_SCHEMA, Trails
from tether_recorder.foxglove.publisher import TOPIC_MAP, TOPIC_POSES, TOPIC_STATIC, TOPICS
from tether_recorder.options import reachable

POSES, STATIC, MAP = TOPIC_POSES, TOPIC_STATIC, TOPIC_MAP


def _trajectory(out: Path) -> tuple[np.ndarray, list[int]]:
    with np.load(out / "trajectory.npz") as f:
        pose, t = f["pose"], f["t"]
    return pose, [round(float(x) * 1e9) for x in t]


def _check_channels(got: Received) -> None:
    """Every topic advertised, each with Foxglove's own schema as the SDK publishes it,
    except the metrics: JSON against our JSON Schema (no Foxglove schema holds them)."""
    channels = {c["topic"]: c for c in got.channels.values()}
    assert set(channels) == set(TOPICS)
    for topic, ch in channels.items():
        if topic == "/metrics":
            assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == \
                ("json", "tether.Metrics", "jsonschema")
            assert json.loads(ch["schema"]) == METRICS_SCHEMA
            continue
        assert ch["encoding"] == ch["schemaEncoding"] == "protobuf", topic
        assert base64.b64decode(ch["schema"]) == foxglove_schema(ch["schemaName"]), topic
    assert channels[POSES]["schemaName"] == "foxglove.PosesInFrame"
    assert channels[MAP]["schemaName"] == "foxglove.SceneUpdate"


def _check_poses(got: Received, pose: np.ndarray, ns: list[int], first: int = 0) -> None:
    """Every tick from ``first`` on, each copy (a subscription elsewhere makes the server
    send the latest again) equal to trajectory.npz."""
    tick = {t: k for k, t in enumerate(ns)}
    received = got.of(POSES)
    assert {t for t, _ in received} == set(ns[first:])
    for t, msg in received:
        assert msg.timestamp.ToNanoseconds() == t
        assert_poses(msg, pose[tick[t]], f"tick {tick[t]}")


def _ticks_of(got: Received, topic: str, ns: list[int]) -> list[int]:
    return sorted({ns.index(t) for t, _ in got.of(topic)})


# -- a live run -----------------------------------------------------------------------


class LiveRun:
    """`tether run --paused --viewer foxglove` of four unicycles, paced: 51 ticks."""

    def __init__(self, tmp: Path) -> None:
        path = tmp / "s.yaml"
        path.write_text(yaml.safe_dump(paper("unicycle_rendezvous", 5.0, agents=4,
                                             realtime=2.0)))
        self.out = tmp / "run"
        self.err = tmp / "run.err"
        self.summary = tmp / "run.out"
        self.port = free_port()
        self.url = f"ws://127.0.0.1:{self.port}"
        with self.err.open("w") as err, self.summary.open("w") as summary:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                 str(self.out), "--paused", "--viewer", "foxglove", "--foxglove-port",
                 str(self.port)], cwd=ROOT, stdout=summary, stderr=err, text=True,
                env=os.environ | {"COLUMNS": "300"})
        wait_until(lambda: "is paused at tick 0" in self.err.read_text()
                   or self.process.poll() is not None, 90, "the run to be paused at tick 0")
        text = self.err.read_text()
        assert f"Foxglove: open {self.url} in the Foxglove app" in text, text
        line = next(x for x in text.splitlines() if "is paused" in x)
        self.run_id = line.split()[1]
        self.reach = line.split(" step 1 ", 1)[1].split()
        # The reach line comes before the services are up: the recorder (and its server)
        # may still be importing.
        wait_until(lambda: reachable("127.0.0.1", self.port, 0.2)
                   or self.process.poll() is not None, 90, "the recorder's Foxglove server")

    async def resume(self) -> None:
        ctl = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "tether_cli.main", "ctl", self.run_id, "resume",
            *self.reach, cwd=ROOT)
        assert await ctl.wait() == 0


async def _follow(run: LiveRun, node: bool) -> tuple[Received, Received, dict[str, Any] | None]:
    """Client A (and node's) from tick 0, the run resumed, client B mid-run; all to the end."""
    async with Client(run.url) as a:
        await a.subscribe_all(set(TOPICS))
        await a.until(lambda g: bool(g.of(POSES)) and bool(g.of(STATIC)), 20)
        assert [t for t, _ in a.got.of(POSES)] == [0]  # held at tick 0, shown at once
        js = None
        if node:
            js = await asyncio.create_subprocess_exec(
                "node", str(NODE_CLIENT / "client.js"), run.url, "120",
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
            assert js.stdout is not None
            async with asyncio.timeout(30):
                assert (await js.stdout.readline()).decode().strip() == "ready"
        await run.resume()
        await a.until(lambda g: max(t for t, _ in g.of(POSES)) >= 2_000_000_000, 60)
        async with Client(run.url) as b:
            await b.subscribe_all(set(TOPICS))
            await asyncio.gather(a.until_closed(90), b.until_closed(90))
        node_out = None
        if js is not None:
            stdout, stderr = await asyncio.wait_for(js.communicate(), 30)
            assert js.returncode == 0, stderr.decode()
            node_out = json.loads(stdout.decode().strip().splitlines()[-1])
        return a.got, b.got, node_out


@pytest.mark.e2e
def test_a_live_run_is_followed_tick_by_tick_by_our_client_and_foxglove_s(
        tmp_path: Path) -> None:
    node = node_client_ready()
    run = LiveRun(tmp_path)
    try:
        a, b, js = asyncio.run(_follow(run, node))
        assert run.process.wait(timeout=60) == 0, run.err.read_text()
    finally:
        if run.process.poll() is None:
            run.process.kill()
            run.process.wait()
        kill_all(leftovers(tmp_path))
    pose, ns = _trajectory(run.out)
    assert len(ns) == 51

    # From tick 0 to the end: every tick, poses bit for bit; the server's time is sim time.
    assert "time" in a.server_info["capabilities"]
    _check_channels(a)
    _check_poses(a, pose, ns)
    for topic in (MAP, "/metrics"):
        assert _ticks_of(a, topic, ns) == list(range(51)), topic
    assert set(a.times) <= set(ns) and a.times[-1] == ns[-1] and set(a.times) == set(ns)
    metrics = {m["tick"]: m for _, m in a.of("/metrics")}
    assert metrics[50]["t"] == 5.0 and set(metrics[50]["phi"]) == {"r0", "r1", "r2", "r3"}
    # The events from the connection on (the SDK keeps none for later subscribers).
    logged = [m.message.split(" ")[0] for _, m in a.of("/events")]
    assert "resumed" in logged and logged[-1] == "run_stop", logged

    # Mid-run: the static scene and the current state at once, then every later tick.
    first = min(ns.index(t) for t, _ in b.of(POSES))
    assert 20 <= first < 50, first
    _check_channels(b)
    _check_poses(b, pose, ns, first)
    assert _ticks_of(b, MAP, ns) == list(range(first, 51))
    (static,) = [m for _, m in b.of(STATIC)]
    assert {e.id for e in static.entities} >= {"world/map/boundary", "world/map/goal"}
    arrived = [topic for topic, _, _ in b.messages]  # at once: with the first states
    before = [t for top, t, _ in b.messages[:arrived.index(STATIC)] if top == POSES]
    assert all(t <= ns[first + 10] for t in before), before

    summary = run.summary.read_text()
    assert f"Foxglove: open {run.url} in the Foxglove app" in summary, summary
    assert f"view {run.out} --foxglove" in summary

    # Both sinks: the Rerun recording too.
    assert (run.out / "recording.rrd").stat().st_size > 0
    assert "51 ticks logged" in (run.out / "logs" / "recorder.log").read_text()

    if js is None:
        return  # node or its packages missing: only allowed outside CI (node_client_ready)
    # Foxglove's own client: the same channels, every tick, the same doubles.
    assert js["errors"] == [], js["errors"]
    assert {c["topic"] for c in js["channels"]} == set(TOPICS)
    for ch in js["channels"]:
        if ch["encoding"] == "protobuf":
            assert base64.b64decode(ch["schema"]) == foxglove_schema(ch["schemaName"])
    assert {int(t) for t, _ in js["poses"]} == set(ns)
    for t, poses in js["poses"]:
        th = pose[ns.index(int(t)), :, 2].tolist()
        want = [[x, y, math.sin(h / 2), math.cos(h / 2)]
                for (x, y), h in zip(pose[ns.index(int(t)), :, :2].tolist(), th, strict=True)]
        assert poses == want, f"node client, t = {t} ns"
    assert {int(t) for t in js["times"]} == set(ns)
    assert ["world/map/boundary" in ids for ids in js["static"]][:1] == [True]


# -- a finished run, played back ------------------------------------------------------


async def _play(url: str, ns: list[int]) -> tuple[Received, dict[str, Any]]:
    seen: dict[str, Any] = {}
    async with Client(url) as c:
        info = c.got.server_info
        await c.subscribe_all(set(TOPICS))
        await c.until(lambda g: bool(g.of(POSES)) and bool(g.of(STATIC)), 20)
        seen["paused at"] = [t for t, _ in c.got.of(POSES)]
        await c.playback("play", speed=20.0, request_id="play")
        # The playback state and the data travel apart: Ended may come before the last tick.
        await c.until(lambda g: any(s["status"] == "Ended" for s in g.playback)
                      and g.of(POSES)[-1][0] == ns[-1], 30)
        seen["played"] = [t for t, _ in c.got.of(POSES)]
        count = len(c.got.of(POSES))
        await c.playback("pause", seek_ns=2_000_000_000, request_id="seek")
        await c.until(lambda g: len(g.of(POSES)) > count
                      and any(s["request_id"] == "seek" for s in g.playback), 20)
        seen["seek"] = c.got.of(POSES)[count:]
        seen["seek state"] = next(s for s in c.got.playback if s["request_id"] == "seek")
        await c.playback("play", speed=1.0, request_id="slow")
        await c.until(lambda g: g.of(POSES)[-1][0] >= 2_500_000_000, 20)
        await c.playback("pause", speed=1.0, request_id="pause")
        await c.until(lambda g: any(s["request_id"] == "pause" for s in g.playback), 20)
        paused = len(c.got.of(POSES))
        with contextlib.suppress(TimeoutError):  # nothing flows while paused (at most the
            await c.until(lambda g: len(g.of(POSES)) > paused + 1, 1.0)  # tick on its way)
        seen["after pause"] = len(c.got.of(POSES)) - paused
        return c.got, seen | {"info": info}


@pytest.mark.e2e
def test_view_foxglove_serves_a_finished_run_with_play_pause_and_seek(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(paper("unicycle_rendezvous", 5.0, agents=4)))
    out = tmp_path / "run"
    done = tether("run", str(path), "--inprocess", "--out", str(out), "-q", "--no-recorder")
    assert done.returncode == 0, done.stderr
    pose, ns = _trajectory(out)
    port = free_port()
    log = tmp_path / "view.out"
    with log.open("w") as f:
        view = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "view", str(out),
                                 "--foxglove", "--foxglove-port", str(port)], cwd=ROOT,
                                stdout=f, stderr=subprocess.STDOUT, text=True)
    try:
        wait_until(lambda: "paused at tick 0" in log.read_text() or view.poll() is not None,
                   60, "tether view to serve")
        assert f"ws://127.0.0.1:{port}" in log.read_text(), log.read_text()
        got, seen = asyncio.run(_play(f"ws://127.0.0.1:{port}", ns))
    finally:
        view.terminate()
        view.wait(timeout=30)
        kill_all(leftovers(tmp_path))
    info = seen["info"]
    assert {"time", "playbackControl"} <= set(info["capabilities"])
    assert info["dataStartTime"] == {"sec": 0, "nsec": 0}
    assert info["dataEndTime"] == {"sec": 5, "nsec": 0}
    _check_channels(got)
    assert seen["paused at"] == [0]  # paused at the start, state 0 shown
    assert seen["played"] == ns  # play: every tick, in order, to the end
    tick = {t: k for k, t in enumerate(ns)}
    for t, msg in got.of(POSES):
        assert_poses(msg, pose[tick[t]], f"tick {tick[t]}")
    ended = next(s for s in got.playback if s["status"] == "Ended")
    assert ended["time"] == ns[-1]
    assert [t for t, _ in seen["seek"]][:1] == [2_000_000_000]  # shown while paused
    state = seen["seek state"]
    assert state["did_seek"] and state["status"] == "Paused" and state["time"] == 2_000_000_000
    assert 2_000_000_000 in got.times
    assert seen["after pause"] <= 1


# -- without the SDK ------------------------------------------------------------------


def _without_sdk(*args: str) -> subprocess.Popen[str]:
    """`tether ARGS` in an interpreter where `import foxglove` fails."""
    code = ("import sys; sys.modules['foxglove'] = None; from tether_cli.main import main; "
            "sys.exit(main(sys.argv[1:]))")
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=os.environ | {"COLUMNS": "200"})


def test_without_the_sdk_each_command_names_the_extra(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(paper("unicycle_rendezvous", 0.5, agents=2)))
    live = _without_sdk("run", str(tmp_path / "s.yaml"), "--viewer", "foxglove", "--out",
                        str(tmp_path / "live"))
    made = tether("run", str(tmp_path / "s.yaml"), "--inprocess", "--out",
                  str(tmp_path / "r"), "-q", "--no-recorder")
    assert made.returncode == 0, made.stderr
    export = _without_sdk("export", str(tmp_path / "r"), "--format", "mcap")
    view = _without_sdk("view", str(tmp_path / "r"), "--foxglove")
    codes = {}
    for name, process in (("run", live), ("export", export), ("view", view)):
        _, stderr = process.communicate(timeout=120)
        codes[name] = process.returncode
        assert "the Foxglove SDK is not installed: install Tether's extra `foxglove` " \
               "(pip install 'tether-cosim[foxglove]'" in stderr.replace("\n", " "), stderr
        assert "Traceback" not in stderr
    assert codes == {"run": 2, "export": 1, "view": 1}  # bad input before anything starts
    assert not (tmp_path / "live").exists() and not (tmp_path / "r" / "recording.mcap").exists()


# -- units ----------------------------------------------------------------------------


def test_viewer_foxglove_options_reach_the_recorder_as_flags() -> None:
    import argparse

    from tether_recorder.options import ViewerOptions, add_viewer_arguments

    parser = argparse.ArgumentParser()
    add_viewer_arguments(parser, foxglove=True)
    port = free_port()
    opts = ViewerOptions.from_args(parser.parse_args(
        ["--viewer", "foxglove", "--foxglove-port", str(port), "--linger", "2"]))
    assert (opts.mode, opts.foxglove, opts.foxglove_port) == ("none", True, port)
    assert opts.foxglove_url == f"ws://127.0.0.1:{port}"
    assert ViewerOptions.from_args(parser.parse_args(opts.argv())) == opts
    assert ViewerOptions.from_args(parser.parse_args([])).foxglove is False
    plain = argparse.ArgumentParser()
    add_viewer_arguments(plain)  # tether field: no run to stream
    with pytest.raises(SystemExit):
        plain.parse_args(["--viewer", "foxglove"])


def test_a_deploy_s_recorder_serves_foxglove_when_its_hosts_file_says_so(
        tmp_path: Path) -> None:
    from tether_deploy.hosts import check_against, load_hosts
    from tether_deploy.plan import make_plan

    port = free_port()
    doc = {"name": "lab", "hosts": {"sim": {"ssh": "tether@10.0.0.2"}}, "router": {"host": "sim"},
           "world": {"host": "sim"}, "agents": [{"host": "sim"}],
           "recorder": {"host": "sim", "viewer": "foxglove", "viewer_bind": "0.0.0.0",
                        "foxglove_port": port}}
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(doc))
    hosts = load_hosts(tmp_path / "hosts.yaml")
    plan = make_plan(hosts, check_against(hosts, ("r0",), "x"), "lab-1")
    argv = next(s.argv for s in plan.services if s.name == "recorder")
    flags = argv[argv.index("--viewer"):]
    assert flags[:2] == ["--viewer", "foxglove"] and "--foxglove-port" in flags
    import argparse

    from tether_recorder.options import ViewerOptions, add_viewer_arguments

    parser = argparse.ArgumentParser()
    add_viewer_arguments(parser, foxglove=True)
    known, _ = parser.parse_known_args(flags)
    opts = ViewerOptions.from_args(known)  # what the recorder there makes of them
    assert (opts.foxglove, opts.foxglove_port, opts.bind) == (True, port, "0.0.0.0")


def test_trails_rewound_for_a_seek_are_the_trails_played_up_to_there() -> None:
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(701, 3, 3))
    scene = SimpleNamespace(n=3, ticks=700)
    for upto in (0, 1, 6, 7, 8, 350, 700, 701):
        played = Trails(scene)  # type: ignore[arg-type]
        for k in range(upto):
            played.add(k, poses[k, :, :2])
        seeked = Trails(scene)  # type: ignore[arg-type]
        seeked.rewind(upto, lambda k: poses[k])
        assert np.array_equal(seeked.points, played.points), upto


def test_a_live_server_nobody_watches_builds_no_message() -> None:
    """A message is built only for a channel with a sink: the recorder pays nothing for a
    viewer that is not there."""
    from tether_recorder.foxglove.live import LiveServer
    from tether_recorder.scene import Scene
    from tether_schemas.loading import load_scenario
    from tether_schemas.wire import StateMsg

    scene = Scene.from_scenario(load_scenario(ROOT / "scenarios" / "uf_formation.yaml"))
    live = LiveServer(scene, "unit", "127.0.0.1", free_port())
    try:
        n = scene.n
        state = StateMsg(tick=0, t=0.0, agent_ids=list(scene.agent_ids),
                         pose=[(float(i), 0.0, 0.0) for i in range(n)], control=[], phi=[],
                         metrics={})
        started = time.perf_counter()
        live.log_states([state] * 100)
        took = time.perf_counter() - started
        assert live.publisher.count == 0 and live.ticks == 100
        assert live.publisher.latest is not None and live.publisher.latest[0] is state
        assert took < 0.5, took
    finally:
        live.close()
