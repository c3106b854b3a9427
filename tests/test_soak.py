"""Soak: 30 minutes of simulated time (18000 ticks) of the UF formation, distributed and
recorded, under seeded random faults of every kind. No tick is lost, every killed agent
comes back, and no process's resident memory grows beyond what it must keep.

The world keeps no per-tick history in memory (its tick log on disk is the
history; trajectory.npz is written from it at the end), so its RSS must stay
flat like the agents'. The recorder's RSS grows with the chunks it writes: Rerun's
FileSink keeps each chunk's metadata in memory for the footer (docs/results.md,
Faults). It is held to a measured bound, RECORDER_SLACK_MB.
The RSS samples are kept in the test's tmp dir (rss.json) and summarised on
stdout (`pytest -s`). About 2 min here (1.5 min of it the run).
"""

from __future__ import annotations

import json
import os
import random
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from proctools import kill_all, leftovers
from scenkit import ROOT, paper
from tether_world.ticklog import LOG_NAME, MAGIC, record_size

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
TICKS = 18000
DT = 0.1
SAMPLE_S = 2.0
TIMEOUT_S = 420.0
SLACK_MB = 15.0  # RSS growth allowed beyond what a process must keep
# The recorder's growth between the two windows, measured: +7 to +28 MB over 5 runs on a
# quiet box; +26 to +34 MB over 6 runs at load 11-18 (rerun-sdk 0.41 and 0.47 alike;
# +4 to +7 MB without the file's footer; docs/results.md). It follows the number of chunks,
# which follows wall time, so it grows with load. 40 MB is about 4 KB/tick over the
# ~10,000 ticks between the windows: it catches a backlog or a fast leak.
RECORDER_SLACK_MB = 40.0
KILLS, STALLS = 6, 4

Doc = dict[str, Any]


def faults(agents: list[str], rng: random.Random) -> list[Doc]:
    """Seeded faults of every kind over the 1800 s. Kills and stalls hit distinct agents,
    one per slot of the run, so that no two restarts overlap and none is refused (the
    supervisor restarts a process at most 3 times)."""
    duration = TICKS * DT
    victims = rng.sample(agents, KILLS + STALLS)
    out: list[Doc] = []
    for k, agent in enumerate(victims[:KILLS]):
        slot = (duration - 200) / KILLS
        out.append({"kind": "kill_agent", "agent": agent,
                    "at": round(100 + slot * (k + rng.uniform(0.1, 0.9)), 1)})
    for k, agent in enumerate(victims[KILLS:]):
        slot = (duration - 200) / STALLS
        out.append({"kind": "stall_agent", "agent": agent,
                    "duration": round(rng.uniform(0.5, 1.5), 2),
                    "at": round(150 + slot * (k + rng.uniform(0.1, 0.8)), 1)})

    def window(length: float) -> Doc:
        start = round(rng.uniform(10, duration - length - 10), 1)
        return {"from": start, "to": round(start + length, 1)}

    for _ in range(6):
        out.append({"kind": "drop_messages", "agent": rng.choice(agents),
                    "channel": rng.choice(["sensor", "command"]),
                    "probability": round(rng.uniform(0.1, 0.5), 2), **window(rng.uniform(5, 30))})
    for _ in range(4):
        out.append({"kind": "delay", "agent": rng.choice(agents), "ticks": rng.randint(1, 10),
                    **window(rng.uniform(5, 20))})
    for _ in range(3):
        out.append({"kind": "partition", "agents": rng.sample(agents, rng.randint(2, 3)),
                    **window(rng.uniform(2, 10))})
    return out


def soak_scenario(seed: int = 7) -> Doc:
    doc = paper("uf_formation", TICKS * DT, realtime=0)
    assert doc["time"]["dt"] == DT
    doc["name"] = "soak"
    doc["lockstep"] = {"deadline": 0.3, "on_miss": "hold"}  # a stall costs ~duration / 0.3 ticks
    doc["faults"] = faults([a["id"] for a in doc["agents"]], random.Random(seed))
    doc["noise"] = {"range_std": 0.01, "bearing_std": 0.005}
    return doc


def rss_mb(pid: int) -> float | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in status.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return None  # a zombie has no memory


def run_processes(logs: Path) -> dict[int, str]:
    """pid -> service name of the run's children, by the log their stdout goes to
    (forked children share the orchestrator's command line; their logs differ)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                target = Path(os.readlink(entry / "fd" / "1"))
            except OSError:
                continue
            if target.parent == logs:
                out[int(entry.name)] = target.stem
    return out


def logged_ticks(path: Path, n: int, series: int) -> int | None:
    """States in the world's tick log so far (None before it exists, or once removed)."""
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC) + 65536)
        size = path.stat().st_size
    except OSError:
        return None
    header = head.index(b"\n", len(MAGIC)) + 1
    return (size - header) // record_size(n, series)


@dataclass
class Soak:
    out: Path
    doc: Doc
    samples: list[Doc]
    wall_s: float
    events: list[Doc]
    printed: bool = False


@pytest.fixture(scope="module")
def soak(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Soak]:
    from tether_core.metrics import SERIES

    tmp = tmp_path_factory.mktemp("soak")
    doc = soak_scenario()
    (tmp / "soak.yaml").write_text(yaml.safe_dump(doc))
    out = tmp / "run"
    n = len(doc["agents"])
    samples: list[Doc] = []
    started = time.monotonic()
    with (tmp / "tether.out").open("wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tether_cli.main", "run", str(tmp / "soak.yaml"),
             "--out", str(out), "-q"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            while True:
                try:  # the sampling period; ends early when the run does
                    proc.wait(timeout=SAMPLE_S)
                    break
                except subprocess.TimeoutExpired:
                    pass
                if time.monotonic() - started > TIMEOUT_S:
                    raise AssertionError(f"the soak did not finish within {TIMEOUT_S:g} s")
                tick = logged_ticks(out / LOG_NAME, n, len(SERIES))
                rss = {f"{name}:{pid}": mb for pid, name in run_processes(out / "logs").items()
                       if (mb := rss_mb(pid)) is not None}
                rrd = out / "recording.rrd"  # how far the recorder's writing has got
                samples.append({"wall": time.monotonic() - started, "tick": tick, "rss": rss,
                                "rrd_bytes": rrd.stat().st_size if rrd.exists() else 0})
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            kill_all(leftovers(tmp))
    wall = time.monotonic() - started
    (tmp / "rss.json").write_text(json.dumps({"samples": samples}, indent=1))
    assert proc.returncode == 0, (tmp / "tether.out").read_text()[-3000:]
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    yield Soak(out, doc, samples, wall, events)


def test_every_tick_ran(soak: Soak) -> None:
    metrics = json.loads((soak.out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == TICKS
    traj = np.load(soak.out / "trajectory.npz")
    assert traj["pose"].shape == (TICKS + 1, 20, 3)
    assert np.isfinite(traj["pose"]).all()
    assert np.allclose(np.diff(traj["t"]), DT) and traj["t"][-1] == pytest.approx(TICKS * DT)
    assert np.load(soak.out / "metrics.npz")["t"].shape == (TICKS + 1,)
    assert not (soak.out / LOG_NAME).exists()  # the arrays were written, the log retired
    print(f"\nsoak: {TICKS} ticks in {soak.wall_s:.0f} s wall, "
          f"{metrics['missed_deadlines']} missed deadlines, faults {metrics['faults']}")


def test_every_fault_acted_and_every_killed_agent_came_back(soak: Soak) -> None:
    events = soak.events
    planned = soak.doc["faults"]
    for fault in (f for f in planned if f["kind"] == "kill_agent"):
        agent = fault["agent"]
        # The world records its own agent_lost at once, the supervisor's events when
        # they arrive over the bus: the file's order is not the order of the facts.
        kill = next(e for e in events if e["kind"] == "fault_injected"
                    and e.get("fault") == "kill_agent" and e.get("agent") == agent)
        lost = next(e for e in events if e["kind"] == "agent_lost" and e["agent"] == agent)
        assert lost["tick"] >= kill["tick"] and lost["wall"] >= kill["wall"] - 0.1
        assert any(e["kind"] == "agent_restarted" and agent in e["agents"]
                   and e["wall"] >= kill["wall"] for e in events), agent
        assert any(e["kind"] == "agent_alive" and e["agent"] == agent
                   and e["tick"] > lost["tick"] for e in events), agent
    metrics = json.loads((soak.out / "metrics.json").read_text())["faults"]
    assert metrics["kill_agent"] == KILLS and metrics["agent_restarts"] == KILLS
    assert metrics["stall_agent"] == STALLS
    ends = [e for e in events if e["kind"] == "fault_end" and e.get("fault") == "stall_agent"]
    assert len(ends) == STALLS
    starts = [e["fault"]["kind"] for e in events if e["kind"] == "fault_start"]
    windowed = [f["kind"] for f in planned if "from" in f]
    assert sorted(starts) == sorted(windowed)
    assert metrics["sensor_dropped"] + metrics["command_dropped"] > 0


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


@dataclass
class Growth:
    key: str  # service name:pid
    early: float  # median MB over ticks 10-25 %
    late: float  # median MB over the second half
    per_10k: float  # least-squares slope, MB per 10000 ticks, from 10 % on
    top: float  # the largest sample, MB

    @property
    def delta(self) -> float:
        return self.late - self.early


def growth(soak: Soak) -> list[Growth]:
    """Per process: RSS over the second half of the run against ticks 10-25 % (after the
    start-up). Printed once."""
    per_pid: dict[str, list[tuple[int, float]]] = {}
    for s in soak.samples:
        if s["tick"] is not None:
            for key, mb in s["rss"].items():
                per_pid.setdefault(key, []).append((s["tick"], mb))
    rows = []
    for key, series in sorted(per_pid.items()):
        net = [(t, mb) for t, mb in series if t >= 0.10 * TICKS]
        early = [mb for t, mb in net if t < 0.25 * TICKS]
        late = [mb for t, mb in net if t >= 0.5 * TICKS]
        if len(early) < 3 or len(late) < 3:
            continue  # a restarted agent that did not live through both windows
        slope = float(np.polyfit([t for t, _ in net], [mb for _, mb in net], 1)[0]) * 1e4
        rows.append(Growth(key, _median(early), _median(late), slope,
                           max(mb for _, mb in series)))
    if not soak.printed:
        soak.printed = True
        print(f"\nRSS (MB), {len(soak.samples)} samples every {SAMPLE_S:g} s:")
        print(f"{'process':<22}{'early':>8}{'late':>8}{'delta':>8}{'/10k ticks':>11}{'max':>8}")
        for r in rows:
            print(f"{r.key:<22}{r.early:8.1f}{r.late:8.1f}{r.delta:+8.1f}{r.per_10k:+11.2f}"
                  f"{r.top:8.1f}")
    return rows


def test_world_and_agent_memory_stays_flat(soak: Soak) -> None:
    rows = [r for r in growth(soak) if not r.key.startswith("recorder:")]
    assert any(r.key.startswith("world:") for r in rows)
    assert sum(r.key.startswith("agent-") for r in rows) >= 10
    grown = [f"{r.key} {r.delta:+.1f} MB" for r in rows if r.delta > SLACK_MB]
    assert not grown, f"RSS grew by more than {SLACK_MB:g} MB: {grown}"


def test_the_recorder_ran_as_one_process_throughout(soak: Soak) -> None:
    seen = {key for s in soak.samples for key in s["rss"] if key.startswith("recorder:")}
    assert len(seen) == 1, f"recorder processes seen: {sorted(seen)}"  # never restarted
    assert [r.key for r in growth(soak) if r.key.startswith("recorder:")] == sorted(seen)


def test_recorder_memory_stays_within_its_measured_bound(soak: Soak) -> None:
    """Not flat (an open recorder issue, docs/results.md), but bounded by what was
    measured (RECORDER_SLACK_MB)."""
    rows = [r for r in growth(soak) if r.key.startswith("recorder:")]
    assert len(rows) == 1, [r.key for r in rows]
    assert rows[0].delta <= RECORDER_SLACK_MB, \
        f"the recorder's RSS grew by {rows[0].delta:+.1f} MB (bound {RECORDER_SLACK_MB:g} MB)"
