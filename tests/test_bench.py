"""The benchmark suite's parts work (a smoke test; the figures come from bench/suite.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from proctools import SUITE_MARKER, require_module, wait_until  # noqa: E402
from report import markdown, plot  # noqa: E402
from suite import machine, measure, plan  # noqa: E402


@pytest.mark.e2e
def test_measurements_and_report(tmp_path: Path) -> None:
    grid = {"task": "formation", "n": 12, "duration": 1.0, "per_process": 4}
    rows = []
    for group, spec in [
        ("scale", {"kind": "bare", **grid, "wire": "per-host", "recorder": True}),
        ("scale", {"kind": "run", "mode": "distributed", **grid, "wire": "per-host",
                   "recorder": True}),
        ("scale", {"kind": "run", "mode": "inprocess", **grid}),
        ("sensing", {"kind": "sensing", **grid, "repeat": 1}),
    ]:
        row = measure(spec) | {"group": group}
        assert "error" not in row, row
        rows.append(row)
    bare, run, inproc, sensing = rows
    assert bare["rate"] > 0 and run["rate"] > 0 and inproc["rate"] > 0
    assert run["ticks"] == 10 and run["connected"] is True
    assert {"world", "recorder", "host-a0-a3"} <= set(run["peak_mb"])
    assert sensing["tree_ms"] > 0 and sensing["all_pairs_ms"] > 0 and sensing["lists_ms"] > 0
    results = {"machine": machine(), "hosts": 3, "quick": True, "command": "test",
               "when": "now", "rows": rows}
    table = markdown(results)
    assert "| 12 |" in table and "Machine:" in table and "**Targets**" in table
    plot(results, tmp_path / "rate.png")
    assert (tmp_path / "rate.png").stat().st_size > 1000


def test_the_plan_covers_every_figure() -> None:
    steps = plan([20, 1000], 4, [10000], quick=False)
    groups = {g for g, _ in steps}
    assert groups == {"uf", "peers", "scale", "big", "sensing", "memory", "messages", "learn"}
    # issue 25: HELICS (three cores) and Mosaik over uf_formation, each between two uf rows
    peers = [s for g, s in steps if g == "peers"]
    assert [(s["peer"], s.get("core")) for s in peers] == [
        ("helics", "ipc"), ("helics", "tcp"), ("helics", "zmq"), ("mosaik", None)]
    assert all(s["file"] == "scenarios/uf_formation.yaml" for s in peers)
    order = [g for g, _ in steps]
    assert all(order[order.index("peers") + 2 * k - 1] == "uf" for k in range(4))
    # issue 23: the environment over uf_formation and 1000 agents, random and MLP actions
    env = [s for g, s in steps if g == "learn"]
    assert {s.get("n") for s in env} == {None, 1000} and any(s.get("policy") for s in env)
    # issue 21: uf_formation and the largest per-host run again, with messages
    talk = [s for g, s in steps if g == "messages"]
    assert [s.get("n") for s in talk] == [None, 1000] and all(s["messages"] == 64 for s in talk)
    per_host = [s for g, s in steps if s.get("wire") == "per-host" and s.get("n") == 1000]
    assert all(s["per_process"] == 250 for s in per_host)
    # lambda_2's share of the rendezvous gap: the same run with it every 10th tick
    assert any(s.get("task") == "rendezvous" and s.get("fiedler_every") == 10 for s in per_host)


def _peer_processes() -> list[int]:
    """The peers' federates and simulators that this test suite started, still running."""
    marker = f"{SUITE_MARKER}={os.environ.get(SUITE_MARKER, '')}".encode()
    out = []
    for entry in Path("/proc").iterdir():
        try:
            cmd = (entry / "cmdline").read_bytes()
            ours = marker in (entry / "environ").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if ours and (b"peer_helics.py" in cmd or b"peer_mosaik.py" in cmd) and ") Z " not in stat:
            out.append(int(entry.name))
    return out


PEERS = [{"peer": "helics", "core": "ipc"}, {"peer": "helics", "core": "tcp"},
         {"peer": "helics", "core": "zmq"}, {"peer": "mosaik"}]


@pytest.mark.e2e
@pytest.mark.parametrize("peer", PEERS, ids=lambda p: "-".join(p.values()))
def test_a_peers_loop_runs_and_reports_a_rate(peer: dict[str, str]) -> None:
    """Issue 25: each peer's loop with 3 agent processes for 10 steps, as the suite runs it
    (a fresh process), every answer checked to carry its step; nothing left behind."""
    require_module("helics" if peer["peer"] == "helics" else "mosaik")
    row = measure({"kind": "peer", **peer, "task": "formation", "n": 3, "duration": 1.0})
    assert "error" not in row, row
    assert row["rate"] > 0 and row["ticks"] == 10 and row["agents"] == 3
    assert row["sensor_bytes"] > row["command_bytes"] > 0
    assert _peer_processes() == []


@pytest.mark.e2e
@pytest.mark.parametrize("peer", [PEERS[0], PEERS[3]], ids=["helics", "mosaik"])
def test_a_killed_launcher_leaves_no_peer_process(peer: dict[str, str],
                                                  tmp_path: Path) -> None:
    """The federates and simulators die with the process that started them, even one
    killed with SIGKILL in the middle of the loop."""
    require_module("helics" if peer["peer"] == "helics" else "mosaik")
    spec = {"kind": "peer", **peer, "task": "formation", "n": 3, "duration": 10000.0}
    launcher = subprocess.Popen([sys.executable, str(ROOT / "bench" / "measure.py"),
                                 json.dumps(spec)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                env=os.environ | {"TMPDIR": str(tmp_path)})  # its logs
    try:
        wait_until(lambda: len(_peer_processes()) == 4, 60, "the world and 3 agents")
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(10)
        # (a federate blocked in HELICS's native code ends by the parent watch's 10 s backstop)
        wait_until(lambda: _peer_processes() == [], 30, "the peer's processes to end")
    finally:
        launcher.kill()
        launcher.wait()
        for pid in _peer_processes():
            os.kill(pid, signal.SIGKILL)


def test_a_missing_peer_is_named_with_its_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import peers

    monkeypatch.setitem(peers.EXTRA, "helics", ("helics", "no_such_module_for_tether"))
    assert peers.missing() == ["no_such_module_for_tether"]
    with pytest.raises(SystemExit, match=r"no_such_module_for_tether, which is not installed.*"
                       r"bash deploy/install.sh bench"):
        peers.peer_rate("helics", 3, 10, 200, 60)
