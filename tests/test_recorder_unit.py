"""The recorder's logging, queue and options, with no bus: recordings read back with Rerun's
own reader (rerun.chunk.RrdReader) and checked by `rerun rrd verify`."""

from __future__ import annotations

import argparse
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from rrdkit import recordings, static_entities, ticks_by_entity, verify
from tether_bus.codec import decode, pack
from tether_orchestrator.inprocess import run_inprocess
from tether_orchestrator.starters import free_port
from tether_recorder import service
from tether_recorder.catchup import CatchUp
from tether_recorder.frames import FrameLogger, describe, strips_arrow
from tether_recorder.offline import record_run_dir
from tether_recorder.options import ViewerOptions, add_viewer_arguments
from tether_recorder.replay import recorded_states
from tether_recorder.scene import Scene, log_scene
from tether_schemas.history import HistoryMsg
from tether_schemas.loading import parse_scenario
from tether_schemas.scenario import Scenario
from tether_schemas.wire import EventMsg
from tether_world.history import History, Request
from tether_world.rundir import RunDirectory
from tether_world.runread import read_run

ROOT = Path(__file__).resolve().parent.parent
MAP_EVERY_TICK = ("agents", "sensing", "graph/links", "graph/escape")
SERIES = ("fiedler", "connected", "error", "heading_error", "distance/min_pair",
          "distance/min_boundary", "edges_broken")


def scenario(name: str, duration: float, n: int | None = None) -> Scenario:
    doc = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    doc["time"]["duration"] = duration
    if n is not None:
        doc["agents"] = doc["agents"][:n]
    return parse_scenario(doc)


@pytest.fixture(scope="module")
def uf_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished in-process UF run directory (5 s, 50 ticks)."""
    path = tmp_path_factory.mktemp("uf")
    run_inprocess(scenario("uf_formation", 5.0), RunDirectory.create(path))
    return path


@pytest.fixture(scope="module")
def rendezvous_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rv")
    run_inprocess(scenario("unicycle_rendezvous", 3.0), RunDirectory.create(path))
    return path


def record(run_dir: Path, rrd: Path, run_id: str = "unit-1", batch: int = 1) -> Path:
    """Log every state and event of ``run_dir`` through FrameLogger into ``rrd``,
    ``batch`` states per call."""
    run = read_run(run_dir)
    scene = Scene.from_scenario(run.scenario)
    rec, blueprint = service.new_recording(run_id, scene)
    rec.save(str(rrd))
    rec.send_blueprint(blueprint)
    log_scene(rec, scene)
    logger = FrameLogger(rec, scene)
    states = list(recorded_states(run))
    for k in range(0, len(states), batch):
        logger.log_states(states[k : k + batch])
    logger.log_event(EventMsg(kind="edge_break", tick=3, t=0.3, agents=["u0", "u1"],
                              distance=2.01))
    rec.disconnect()
    return rrd


def test_every_tick_and_every_entity_kind_of_a_formation(uf_run: Path, tmp_path: Path) -> None:
    rrd = record(uf_run, tmp_path / "uf.rrd")
    assert verify(rrd).returncode == 0
    assert recordings(rrd) == [("tether", "unit-1")]
    ticks = ticks_by_entity(rrd)
    every = set(range(51))
    for kind in (*MAP_EVERY_TICK, "graph/formation", "graph/broken", "desired",
                 "desired/edges"):
        assert ticks[f"/world/map/{kind}"] == every, kind
    for name in SERIES:
        assert ticks[f"/metrics/{name}"] == every, name
    assert ticks["/metrics/phi"] == every - {0}  # no command has been applied at tick 0
    assert {0, 50} <= ticks["/world/map/trails"]
    assert ticks["/events"] == {3}
    assert {"/world/map", "/world/map/boundary", "/world/map/obstacles",
            "/world/map/obstacles/buffer"} <= static_entities(rrd)


def test_unicycles_have_heading_arrows_and_a_goal(rendezvous_run: Path, tmp_path: Path) -> None:
    rrd = record(rendezvous_run, tmp_path / "rv.rrd")
    assert verify(rrd).returncode == 0
    ticks = ticks_by_entity(rrd)
    for kind in (*MAP_EVERY_TICK, "agents/heading"):
        assert ticks[f"/world/map/{kind}"] == set(range(31)), kind
    assert "/world/map/desired" not in ticks  # no shape in a rendezvous
    assert {"/world/map/goal", "/world/map/goal/heading"} <= static_entities(rrd)


def test_logged_positions_are_the_world_s(uf_run: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = record(uf_run, tmp_path / "uf.rrd")
    pose = np.load(uf_run / "trajectory.npz")["pose"]
    seen = 0
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path != "/world/map/agents" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for tick, points in zip(batch.column("tick").to_pylist(),
                                batch.column("Points2D:positions").to_pylist(), strict=True):
            assert np.allclose(points, pose[tick, :, :2].astype(np.float32)), tick
            seen += 1
    assert seen == 51


def agent_positions(rrd: Path) -> dict[int, list[list[float]]]:
    from rerun.chunk import RrdReader

    out: dict[int, list[list[float]]] = {}
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path == "/world/map/agents" and not chunk.is_static:
            batch = chunk.to_record_batch()
            out.update(zip(batch.column("tick").to_pylist(),
                           batch.column("Points2D:positions").to_pylist(), strict=True))
    return out


def test_batched_logging_records_the_same_as_logging_per_tick(uf_run: Path,
                                                              tmp_path: Path) -> None:
    """A recorder that fell behind logs many states per call (send_columns)."""
    one = record(uf_run, tmp_path / "one.rrd")
    many = record(uf_run, tmp_path / "many.rrd", batch=16)  # 3 x 16 in columns, 3 per tick
    assert verify(many).returncode == 0
    assert ticks_by_entity(many) == ticks_by_entity(one)
    assert agent_positions(many) == agent_positions(one)


def test_offline_recording_of_a_run_directory(uf_run: Path) -> None:
    rrd = record_run_dir(uf_run, say=lambda _: None)
    assert rrd == uf_run / "recording.rrd"
    assert verify(rrd).returncode == 0
    assert ticks_by_entity(rrd)["/world/map/agents"] == set(range(51))
    assert ticks_by_entity(rrd)["/events"] == {0, 50}  # run_start and run_stop


@pytest.mark.parametrize("mode", ["serve", "web"])
def test_a_port_taken_after_the_check_falls_back_to_the_file(
        uf_run: Path, tmp_path: Path, mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another process binds the port between the check and Rerun's bind (the check is
    made to pass here): rerun raises RuntimeError, and the recording still goes whole to
    the file."""
    from tether_recorder import viewer

    monkeypatch.setattr(viewer, "port_free", lambda *_: True)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        other = free_port()
        grpc, web = (port, other) if mode == "serve" else (other, port)
        options = ViewerOptions(mode=mode, port=grpc, web_port=web)
        said: list[str] = []
        rrd = record_run_dir(uf_run, tmp_path / "fallback.rrd", options, said.append)
    assert any(f"viewer mode {mode!r} unavailable" in x and "in use" in x for x in said), said
    assert verify(rrd).returncode == 0
    assert ticks_by_entity(rrd)["/world/map/agents"] == set(range(51))


def test_strips_arrow_equals_rerun_s_own_conversion() -> None:
    from rerun.components import LineStrip2DBatch

    strips = np.random.default_rng(0).random((37, 5, 2)).astype(np.float32)
    assert strips_arrow(strips).equals(LineStrip2DBatch(strips).as_arrow_array())
    assert len(strips_arrow(np.zeros((0, 2, 2), dtype=np.float32))) == 0


def test_describe_events() -> None:
    event = EventMsg(kind="edge_break", tick=3, t=0.3, agents=["u0", "u1"], distance=2.0123)
    assert describe(event) == "edge_break: u0–u1 at 2.012 m"
    assert describe(EventMsg(kind="deadline_missed", tick=1, agent="r1", policy="hold")) == \
        "deadline_missed (agent=r1, policy=hold)"


# -- the queue between zenoh and the worker ----------------------------------------------


class Sample:
    def __init__(self, payload: bytes, key: str = "", kind: object = None) -> None:
        self.payload = self
        self.data = payload
        self.key_expr = key
        self.kind = kind

    def to_bytes(self) -> bytes:
        return self.data


class Counting:
    """A FrameLogger stand-in that remembers what it was given."""

    def __init__(self) -> None:
        self.states: list[int] = []
        self.events: list[str] = []
        self.ticks_logged = 0

    def log_states(self, msgs: list[object]) -> None:
        self.states.extend(m.tick for m in msgs)  # type: ignore[attr-defined]

    def log_event(self, msg: object) -> None:
        self.events.append(msg.kind)  # type: ignore[attr-defined]


def state(tick: int) -> bytes:
    return pack({"kind": "state", "tick": tick, "t": tick * 0.1, "agent_ids": ["a"],
                 "pose": [[0.0, 0.0, 0.0]], "control": [], "phi": [], "metrics": {}})


@pytest.fixture
def recorder() -> Iterator[service.Recorder]:
    rec = service.Recorder("r1", Counting())  # type: ignore[arg-type]
    yield rec
    rec.stop()


def test_run_stop_before_the_last_state_waits_for_it(recorder: service.Recorder) -> None:
    """zenoh runs each callback subscriber on its own thread: events can overtake states."""
    recorder.on_state(Sample(state(0)))
    recorder.on_event(Sample(pack({"kind": "run_stop", "tick": 1, "t": 0.1})))
    recorder.on_event(Sample(b"\x00garbage"))
    recorder.on_state(Sample(state(1)))
    recorder.work()  # returns once done
    assert recorder.done.is_set()
    assert recorder.logger.states == [0, 1]  # type: ignore[attr-defined]
    assert recorder.logger.events == ["run_stop"]  # type: ignore[attr-defined]
    assert recorder.bad == 1 and "tick 1" in recorder.reason


def test_the_world_going_away_ends_the_recording(recorder: service.Recorder,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import zenoh

    monkeypatch.setattr(service, "GONE_GRACE", 0.0)
    recorder.on_state(Sample(state(0)))
    recorder.on_token(Sample(b"", "tether/r1/alive/world/world", zenoh.SampleKind.DELETE))
    recorder.work()
    assert recorder.done.is_set() and "without a run_stop" in recorder.reason


class LateWorld:
    """A HistoryClient stand-in on a session that has not learned of the world's queryable
    yet (a query then finds nobody and returns at once): the first ``unanswered`` state
    queries get no answer, then the world answers from ``run_dir``."""

    def __init__(self, run_dir: Path, unanswered: int) -> None:
        self.run_id = "late-1"
        self.world = History(run_dir, "k")
        self.unanswered = unanswered

    def states(self, first: int, last: int | None = None) -> list[HistoryMsg] | None:
        if self.unanswered:
            self.unanswered -= 1
            return None
        return self._replies(Request(first, last))

    def events(self, offset: int) -> list[HistoryMsg]:
        return self._replies(Request(events=offset))

    def _replies(self, request: Request) -> list[HistoryMsg]:
        return [decode(pack(m), HistoryMsg) for m in self.world.answer(request)]


def test_a_world_that_answers_only_a_moment_after_the_first_query_is_caught_up(
        uf_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A recorder started by hand during a run once took the unanswered first query for
    "no world": no events from the history, and no "caught up" line."""
    sink = Counting()
    ids = [str(a) for a in np.load(uf_run / "trajectory.npz")["agent_ids"]]
    catchup = CatchUp(LateWorld(uf_run, 3), sink, ids, threading.Event())  # type: ignore[arg-type]
    assert catchup.run()
    assert sink.states == list(range(51)) and catchup.from_history == 51
    assert sink.events[0] == "run_start" and sink.events[-1] == "run_stop"
    assert (f"caught up from the world's history: 51 states, {len(sink.events)} events"
            in capsys.readouterr().out)


# -- options ---------------------------------------------------------------------------


def viewer_args(*argv: str) -> ViewerOptions:
    parser = argparse.ArgumentParser()
    add_viewer_arguments(parser)
    return ViewerOptions.from_args(parser.parse_args(list(argv)))


def test_viewer_options() -> None:
    assert viewer_args().mode == "none"
    url = "rerun+http://127.0.0.1:9999/relay"
    connect = viewer_args("--connect-viewer", url)
    assert connect.mode == "connect" and connect.url == url
    assert viewer_args(*connect.argv()) == connect
    with pytest.raises(ValueError, match="needs --connect-viewer"):
        viewer_args("--viewer", "connect")
    with pytest.raises(ValueError, match="not a Rerun gRPC URL"):
        viewer_args("--connect-viewer", "http://x")
    with pytest.raises(ValueError, match="goes with --viewer connect"):
        viewer_args("--viewer", "serve", "--connect-viewer", url)
    web = viewer_args("--viewer", "web", "--viewer-port", "19876", "--web-port", "19090")
    assert web.announce() == ("Rerun web viewer: http://127.0.0.1:19090/"
                              "?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A19876%2Frelay")


def test_a_busy_port_is_an_error_when_asked_for_and_avoided_by_default() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match="in use"):
            viewer_args("--viewer", "serve", "--viewer-port", str(port))
        assert viewer_args("--viewer", "none", "--viewer-port", str(port)).port == port
