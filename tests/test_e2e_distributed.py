"""The distributed run end to end: real processes, real Zenoh sessions on loopback."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from proctools import wait_until
from runkit import ROOT, assert_made_as_asked, assert_same_trajectory, tether
from scenkit import paper
from tether_bus.config import ZenohOptions
from tether_core.errors import SimulationError
from tether_orchestrator import distributed
from tether_orchestrator.distributed import run_distributed
from tether_orchestrator.inprocess import run_inprocess
from tether_orchestrator.starters import Children
from tether_schemas.loading import parse_scenario
from tether_world.rundir import RunDirectory

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]


def small(duration: float = 2.0, n: int = 4, realtime: float | None = None) -> dict[str, Any]:
    return paper("unicycle_rendezvous", duration, agents=n, realtime=realtime)


def test_full_small_run_from_the_command_line(tmp_path: Path) -> None:
    doc = small()
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    result = tether("run", str(path), "--out", str(tmp_path / "run"))
    assert result.returncode == 0, result.stderr
    run = tmp_path / "run"
    for name in ("scenario.json", "trajectory.npz", "metrics.json", "metrics.npz", "events.jsonl"):
        assert (run / name).exists(), name
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["mode"] == "distributed" and metrics["status"] == "completed"
    assert metrics["ticks"] == 20 and metrics["missed_deadlines"] == 0
    events = [json.loads(x)["kind"] for x in (run / "events.jsonl").read_text().splitlines()]
    assert events[0] == "run_start" and events[-1] == "run_stop"
    assert_made_as_asked(run, doc)
    assert_same_trajectory(run, doc)
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("per_process", [1, 3])
def test_agents_per_process(tmp_path: Path, per_process: int) -> None:
    doc = small(n=6)
    outcome = run_distributed(parse_scenario(doc), RunDirectory.create(tmp_path),
                              ZenohOptions(), agents_per_process=per_process)
    assert outcome.status == "completed"
    hosts = sorted(p.name for p in (tmp_path / "logs").iterdir())
    assert len(hosts) == 1 + -(-6 // per_process)  # the world and the agent processes
    assert_made_as_asked(tmp_path, doc, "--agents-per-process", str(per_process),
                         "--no-recorder")  # run_distributed starts no recorder unless asked
    assert_same_trajectory(tmp_path, doc)


def test_liveliness_deadline_names_the_missing_agents(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    real = distributed.agent_groups

    def without_r2(ids: tuple[str, ...], per: int) -> list[list[str]]:
        return [[a for a in g if a != "r2"] for g in real(ids, per) if g != ["r2"]]

    monkeypatch.setattr(distributed, "agent_groups", without_r2)
    # r2 is named; on a loaded machine others may not have made it in 3 s either.
    with pytest.raises(SimulationError, match=r"never came alive within 3 s: .*\br2\b"):
        run_distributed(parse_scenario(small()), RunDirectory.create(tmp_path), ZenohOptions(),
                        startup_timeout=3.0)


def test_a_killed_agent_is_restarted_and_the_run_completes(tmp_path: Path) -> None:
    doc = small(duration=25.0, realtime=5.0)  # 5 s of wall time: room for a kill and a restart
    started: list[Children] = []
    killed = threading.Event()

    def progress(tick: int, total: int, note: str = "") -> None:
        if tick >= 5 and not killed.is_set():
            victim = next(c for c in started[0].children if c.name == "agent-r1")
            os.kill(victim.process.pid, signal.SIGKILL)
            killed.set()

    outcome = run_distributed(parse_scenario(doc), RunDirectory.create(tmp_path), ZenohOptions(),
                              progress=progress, on_started=started.append)
    assert killed.is_set()
    assert outcome.status == "completed" and outcome.metrics["ticks"] == 250
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "agent_died" in kinds and "agent_restarted" in kinds and "agent_lost" in kinds
    assert kinds.index("agent_died") < kinds.index("agent_restarted")
    assert any(e["kind"] == "agent_alive" and e["agent"] == "r1" for e in events)
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["pose"].shape[0] == 251
    assert_made_as_asked(tmp_path, doc, "--no-recorder", restarts=1)


@pytest.mark.parametrize("fault", [
    {"kind": "kill_agent", "agent": "r2", "at": 1.0},
    {"kind": "stall_agent", "agent": "r2", "at": 1.0, "duration": 1.5},
], ids=["kill_agent", "stall_agent"])
def test_process_faults_from_the_scenario(tmp_path: Path, fault: dict) -> None:  # type: ignore[type-arg]
    doc = small(duration=20.0, realtime=5.0)
    doc["lockstep"] = {"deadline": 0.3, "on_miss": "hold"}
    doc["faults"] = [fault]
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    result = tether("run", str(path), "--out", str(tmp_path / "run"), "-q")
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == 200
    assert_made_as_asked(tmp_path / "run", doc, restarts=int(fault["kind"] == "kill_agent"))
    events = [json.loads(x) for x in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "fault_injected" in kinds
    assert metrics["faults"][fault["kind"]] == 1
    if fault["kind"] == "kill_agent":
        assert "agent_restarted" in kinds
        assert metrics["faults"]["agent_restarts"] == 1
    else:
        assert "fault_end" in kinds and metrics["missed_deadlines"] >= 1


def test_two_runs_at_once_do_not_disturb_each_other(tmp_path: Path) -> None:
    docs = []
    procs = []
    for k in range(2):
        doc = small(duration=3.0)
        doc["seed"] = k
        for agent in doc["agents"]:
            agent.pop("start")
        docs.append(doc)
        path = tmp_path / f"s{k}.yaml"
        path.write_text(yaml.safe_dump(doc))
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
             str(tmp_path / f"run{k}"), "-q"], cwd=ROOT))
    for p in procs:
        assert p.wait(timeout=120) == 0
    for k, doc in enumerate(docs):
        assert_made_as_asked(tmp_path / f"run{k}", doc)
        assert_same_trajectory(tmp_path / f"run{k}", copy.deepcopy(doc))


def test_ctrl_c_stops_the_run_cleanly(tmp_path: Path) -> None:
    doc = small(duration=60.0, realtime=5.0)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                             str(out), "-q"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    events = out / "events.jsonl"
    wait_until(lambda: events.exists() and "run_start" in events.read_text(), 60.0,
               "the run to start")
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Interrupted" in stderr and "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and "Ctrl-C" in metrics["stop_reason"]
    traj = np.load(out / "trajectory.npz")
    assert traj["pose"].shape[0] == metrics["ticks"] + 1


def test_malformed_bus_traffic_is_dropped_and_changes_nothing(tmp_path: Path) -> None:
    """A rogue peer floods command keys with garbage; the world drops it and goes on."""
    import zenoh

    from tether_bus import keys
    from tether_bus.codec import pack
    from tether_bus.config import open_session
    from tether_orchestrator.starters import free_port

    doc = small(duration=4.0, realtime=4.0)  # ~1 s of wall time for the flood to land in
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    seen: dict[str, int] = {}

    def on_state(sample: zenoh.Sample) -> None:
        run = str(sample.key_expr).split("/")[1]
        seen[run] = seen.get(run, 0) + 1

    with open_session(ZenohOptions(listen=(endpoint,))) as rogue, \
            rogue.declare_subscriber("tether/*/world/state", on_state):
        proc = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", str(path),
                                 "--out", str(tmp_path / "run"), "-q", "-e", endpoint], cwd=ROOT)
        wait_until(lambda: bool(seen), 60.0, "the world's first state")
        run = next(iter(seen))
        bad = [
            b"\x00\xffnot msgpack",
            pack({"kind": "command", "tick": 0, "control": [float("nan"), 0.0], "phi": 0.0}),
            pack({"kind": "command", "tick": 0, "control": [1.0, 2.0, 3.0], "phi": 0.0}),
            pack({"kind": "command", "tick": 10**6, "control": [1.0, 2.0], "phi": 0.0}),
            pack({"kind": "state", "tick": 1}),
        ]
        for _ in range(200):
            for payload in bad:
                rogue.put(keys.command(run, "r1"), payload)
            rogue.put(keys.command(run, "intruder"), bad[3])
        assert proc.wait(timeout=120) == 0
    assert_made_as_asked(tmp_path / "run", doc, "-e", endpoint)
    assert_same_trajectory(tmp_path / "run", doc)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["commands_dropped"] >= 1200
    drops = [json.loads(x) for x in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    reasons = {e["reason"] for e in drops if e["kind"] == "command_dropped"}
    assert {"malformed", "future_tick", "unknown_agent"} <= reasons


def test_a_killed_world_leaves_a_finished_run_directory(tmp_path: Path) -> None:
    doc = small(duration=60.0, realtime=5.0)
    started: list[Children] = []
    killed = threading.Event()

    def progress(tick: int, total: int, note: str = "") -> None:
        if tick >= 10 and not killed.is_set():
            world = next(c for c in started[0].children if c.name == "world")
            os.kill(world.process.pid, signal.SIGKILL)
            killed.set()

    with pytest.raises(SimulationError, match=r"finished from ticks\.log"):
        run_distributed(parse_scenario(doc), RunDirectory.create(tmp_path), ZenohOptions(),
                        progress=progress, on_started=started.append)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["status"] == "crashed" and metrics["ticks"] >= 10
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["pose"].shape[0] == metrics["ticks"] + 1
    reference = run_inprocess(parse_scenario(doc))[0].trajectory()
    k = metrics["ticks"] + 1
    assert traj["pose"].tobytes() == reference["pose"][:k].tobytes()
