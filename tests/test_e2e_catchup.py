"""Nothing lost when the recorder dies or comes late: it catches up from the world's
history (world/history), so recording.rrd ends complete, each tick exactly once.

Runs are `python -m tether_cli.main run` subprocesses (a pytest process that has opened
a zenoh session could no longer fork the services).
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from proctools import wait_until
from rrdkit import verify
from test_e2e_recorder import recorder_pid, small
from test_router import (
    Router,
    router,  # noqa: F401  (the fixture)
)
from tether_world.ticklog import LOG_NAME, read_log

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.usefixtures("no_orphans")]
ROOT = Path(__file__).resolve().parent.parent
EVERY_TICK = ("/world/map/agents", "/world/map/sensing", "/world/map/graph/links",
              "/metrics/error", "/metrics/distance/min_pair")


def rows_per_tick(rrd: Path) -> dict[str, collections.Counter[int]]:
    """Entity -> how many rows it has at each tick (static data not counted)."""
    from rerun.chunk import RrdReader

    rows: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        for chunk in RrdReader(str(rrd)).stream():
            if not chunk.is_static and "tick" in chunk.timeline_names:
                rows[chunk.entity_path].update(
                    chunk.to_record_batch().column("tick").to_pylist())
    return rows


def assert_complete(rrd: Path, ticks: int) -> None:
    """Every tick 0..ticks exactly once for the per-tick entities; a valid footer."""
    check = verify(rrd)
    assert check.returncode == 0, check.stdout + check.stderr
    rows = rows_per_tick(rrd)
    once = collections.Counter(range(ticks + 1))
    for entity in EVERY_TICK:
        assert rows[entity] == once, entity
    assert rows["/metrics/phi"] == once - collections.Counter([0])
    assert {0, ticks} <= set(rows["/events"])


def ticks_logged(out: Path) -> int:
    try:
        return len(read_log(out / LOG_NAME).t)
    except (OSError, ValueError):
        return 0


def events(out: Path) -> list[dict]:  # type: ignore[type-arg]
    return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]


def start_run(scenario: Path, out: Path, *flags: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(scenario), "--out", str(out),
         "-q", *flags], cwd=ROOT, stderr=subprocess.PIPE, text=True)


def test_a_killed_recorder_is_restarted_and_the_recording_ends_complete(
        tmp_path: Path) -> None:
    out = tmp_path / "run"
    run = start_run(small(tmp_path, 20.0, realtime=2.0), out)  # 200 ticks in ~10 s
    wait_until(lambda: ticks_logged(out) > 30 or run.poll() is not None, 60.0, "tick 30")
    pid = recorder_pid(out)
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    log = out / "logs" / "recorder.log"

    def caught_up() -> bool:
        return log.exists() and "caught up from the world's history" in log.read_text()

    wait_until(lambda: caught_up() or run.poll() is not None, 60.0, "the restarted recorder")
    took = time.monotonic() - killed
    at_tick = ticks_logged(out)
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr
    assert "recorder process was killed by signal 9" in stderr and "restarted 1 time" in stderr
    kinds = [e["kind"] for e in events(out)]
    assert kinds.count("recorder_died") == 1 and kinds.count("recorder_restarted") == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == 200
    assert metrics["faults"]["recorder_restarts"] == 1
    assert_complete(out / "recording.rrd", 200)
    text = log.read_text()
    assert "201 ticks logged" in text and "from the world's history" in text
    print(f"\nkill -> restarted recorder caught up: {took:.2f} s (world at tick {at_tick}); "
          f"{text.splitlines()[0]}")


def test_a_recorder_started_by_hand_late_records_the_whole_run(
        tmp_path: Path, router: Router) -> None:  # noqa: F811
    out = tmp_path / "run"
    run = start_run(small(tmp_path, 10.0, realtime=2.0), out, "--no-recorder",
                    "-e", router.endpoint)
    wait_until(lambda: ticks_logged(out) > 40 or run.poll() is not None, 60.0, "tick 40")
    run_id = events(out)[0]["run_id"]
    late = subprocess.run(
        [sys.executable, "-m", "tether_cli.main", "recorder", "--run", run_id, "--out",
         str(out), "-e", router.endpoint], cwd=ROOT, capture_output=True, text=True,
        timeout=120)
    assert late.returncode == 0, late.stdout + late.stderr
    assert "caught up from the world's history" in late.stdout
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr
    assert_complete(out / "recording.rrd", 100)


def test_a_recorder_started_after_the_run_records_the_run_directory(tmp_path: Path) -> None:
    out = tmp_path / "run"
    run = start_run(small(tmp_path, 2.0), out, "--no-recorder")
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr
    run_id = json.loads((out / "metrics.json").read_text())["run_id"]
    after = subprocess.run(
        [sys.executable, "-m", "tether_cli.main", "recorder", "--run", run_id, "--out",
         str(out), "--rrd", str(tmp_path / "after.rrd")], cwd=ROOT, capture_output=True,
        text=True, timeout=120)
    assert after.returncode == 0, after.stdout + after.stderr
    assert "21 ticks logged" in after.stdout
    assert_complete(tmp_path / "after.rrd", 20)
