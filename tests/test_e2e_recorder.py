"""The recorder in real distributed runs: complete recordings, the viewer modes, and a
recorder that dies without holding the world back.

Runs are started as `python -m tether_cli.main run` subprocesses: a pytest process
that has opened a zenoh session could no longer fork the services quickly.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from proctools import wait_until
from rrdkit import recordings, ticks_by_entity, verify
from tether_orchestrator.starters import free_port
from tether_recorder.viewer import rerun_executable

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.usefixtures("no_orphans")]
ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def small(tmp_path: Path, duration: float = 2.0, realtime: float = 0.0, n: int = 4) -> Path:
    doc = yaml.safe_load((SCENARIOS / "unicycle_rendezvous.yaml").read_text())
    doc["time"].update(duration=duration, realtime=realtime)
    doc["agents"] = doc["agents"][:n]
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def tether(*args: str, env: dict[str, str] | None = None,
           timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, env=env)


@pytest.fixture
def receivers() -> Iterator[list[subprocess.Popen[bytes]]]:
    """`rerun` processes a test starts; stopped at the end whatever happened."""
    procs: list[subprocess.Popen[bytes]] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(10)


def test_distributed_uf_run_leaves_a_complete_verified_recording(tmp_path: Path) -> None:
    out = tmp_path / "uf"
    result = tether("run", str(SCENARIOS / "uf_formation.yaml"), "--out", str(out))
    assert result.returncode == 0, result.stderr
    rrd = out / "recording.rrd"
    assert f"tether view {out}" in " ".join(result.stdout.split())  # the summary points to it
    check = verify(rrd)
    assert check.returncode == 0, check.stdout + check.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert recordings(rrd) == [("tether", metrics["run_id"])]
    ticks = ticks_by_entity(rrd)
    every = set(range(501))
    for entity in ("world/map/agents", "world/map/sensing", "world/map/graph/links",
                   "world/map/graph/formation", "world/map/desired", "metrics/fiedler",
                   "metrics/error", "metrics/distance/min_pair"):
        assert ticks[f"/{entity}"] == every, entity
    assert ticks["/metrics/phi"] == every - {0}
    assert {0, 500} <= ticks["/events"]
    log = (out / "logs" / "recorder.log").read_text()
    assert "501 ticks logged" in log and "the run stopped at tick 500" in log


def test_serve_mode_a_second_process_attaches_and_receives(
        tmp_path: Path, receivers: list[subprocess.Popen[bytes]]) -> None:
    port = free_port()
    url = f"rerun+http://127.0.0.1:{port}/relay"
    out = tmp_path / "run"
    run = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(small(tmp_path, 3.0, realtime=1.0)),
         "--out", str(out), "-q", "--viewer", "serve", "--viewer-port", str(port)],
        cwd=ROOT, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: listening(port) or run.poll() is not None, 60.0, "the recorder to serve")
    received = tmp_path / "recv.rrd"
    receivers.append(subprocess.Popen(
        [rerun_executable(), "--port", str(free_port()), "--save", str(received), url],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr
    assert f"rerun --connect {url}" in stderr  # the orchestrator told the user where
    assert receivers[0].wait(30) == 0  # it ends by itself when the server closes
    assert verify(received).returncode == 0
    assert ticks_by_entity(received)["/world/map/agents"] == set(range(31))
    assert verify(out / "recording.rrd").returncode == 0


def pushed_ticks(rrd: Path) -> set[int]:
    """Ticks of the agents in a file another process is still writing (no footer yet)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        return ticks_by_entity(rrd).get("/world/map/agents", set()) if rrd.exists() else set()


def test_connect_mode_streams_into_a_running_viewer(
        tmp_path: Path, receivers: list[subprocess.Popen[bytes]]) -> None:
    port = free_port()
    received = tmp_path / "pushed.rrd"  # `rerun --save` without a URL: the SDK pushes to it
    receivers.append(subprocess.Popen(
        [rerun_executable(), "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    wait_until(lambda: listening(port), 30.0, "the receiving viewer to listen")
    result = tether("run", str(small(tmp_path)), "--out", str(tmp_path / "run"), "-q",
                    "--connect-viewer", f"rerun+http://127.0.0.1:{port}/relay")
    assert result.returncode == 0, result.stderr
    wait_until(lambda: pushed_ticks(received) == set(range(21)), 30.0, "every tick at the viewer")
    receivers[0].send_signal(signal.SIGINT)
    receivers[0].wait(30)


def test_unavailable_viewers_warn_and_the_run_still_records(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    spawn = tether("run", str(small(tmp_path)), "--out", str(tmp_path / "spawn"), "-q",
                   "--viewer", "spawn", "--viewer-port", str(free_port()), env=env)
    assert spawn.returncode == 0, spawn.stderr
    assert "viewer mode 'spawn' unavailable: the native viewer exited" in spawn.stderr
    assert "DISPLAY" in spawn.stderr and "--viewer web" in spawn.stderr
    assert verify(tmp_path / "spawn" / "recording.rrd").returncode == 0
    dead = tether("run", str(small(tmp_path)), "--out", str(tmp_path / "dead"), "-q",
                  "--connect-viewer", f"rerun+http://127.0.0.1:{free_port()}/relay")
    assert dead.returncode == 0, dead.stderr
    assert "no viewer answers at" in dead.stderr
    assert verify(tmp_path / "dead" / "recording.rrd").returncode == 0


def recorder_pid(out: Path) -> int | None:
    """The forked recorder: the process whose stdout is DIR/logs/recorder.log."""
    log = str(out / "logs" / "recorder.log")
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and os.readlink(entry / "fd" / "1") == log:
                return int(entry.name)
        except OSError:
            continue
    return None


def test_a_killed_recorder_does_not_hold_the_world_back(tmp_path: Path) -> None:
    out = tmp_path / "run"
    run = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(small(tmp_path, 4.0, realtime=2.0)),
         "--out", str(out), "-q"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    events = out / "events.jsonl"
    wait_until(lambda: events.exists() and "run_start" in events.read_text(), 60.0,
               "the run to start")
    pid = recorder_pid(out)
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr
    assert "recorder process was killed by signal 9" in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == 40
    assert np.load(out / "trajectory.npz")["pose"].shape[0] == 41
