"""Faults in users' controllers: a controller that raises or answers NaN costs that agent
its command for the tick (an event, a count, the miss policy), never the run; the world
does not wait for the deadline; the distributed run still equals the in-process run bit
for bit. A constructor that raises stops the run before tick 0, naming the agent."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from runkit import ROOT, assert_same_trajectory, run_document, tether
from scenkit import paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

TESTS = str(ROOT / "tests")


@pytest.fixture(autouse=True)
def _kit_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    """Agent processes import controllerkit from tests/."""
    monkeypatch.setenv("PYTHONPATH", TESTS)


def faulty(controller: dict[str, Any], agent: int = 3, *, on_miss: str = "hold",
           deadline: float = 30.0) -> dict[str, Any]:
    """uf_formation for 2 s, agent ``agent`` on ``controller``; a deadline far longer
    than the run, so that a world waiting for it would show."""
    doc = paper("uf_formation", 2.0)
    doc["agents"][agent]["controller"] = controller
    doc["lockstep"] = {"deadline": deadline, "on_miss": on_miss}
    return doc


def events(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]


def test_a_raising_controller_is_an_event_and_the_miss_policy_in_process(
        tmp_path: Path) -> None:
    from tether_world.rundir import RunDirectory

    doc = faulty({"use": "controllerkit:RaiseAt", "params": {"ticks": [5, 6, 7]}})
    sim, outcome = run_inprocess(parse_scenario(doc), RunDirectory.create(tmp_path))
    assert outcome.status == "completed"
    assert outcome.metrics["controller_errors"] == 3
    got = events(tmp_path)
    errors = [e for e in got if e["kind"] == "controller_error"]
    assert [(e["tick"], e["agent"], e["exception"], e["message"]) for e in errors] == [
        (5, "u3", "RuntimeError", "boom")]  # the same error again is not a new event
    lost = [(e["tick"], e["cause"]) for e in got if e["kind"] == "command_lost"]
    assert lost == [(5, "controller_error"), (6, "controller_error"), (7, "controller_error")]
    control = sim.trajectory()["control"]
    assert np.array_equal(control[5:8, 3], np.repeat(control[4:5, 3], 3, axis=0))  # hold


def test_controller_error_events_are_bounded(tmp_path: Path) -> None:
    from tether_world.rundir import RunDirectory

    doc = faulty({"use": "controllerkit:RaiseAt",
                  "params": {"ticks": list(range(20)), "vary": True}})
    _, outcome = run_inprocess(parse_scenario(doc), RunDirectory.create(tmp_path))
    assert outcome.metrics["controller_errors"] == 20
    assert sum(e["kind"] == "controller_error" for e in events(tmp_path)) == 10


def test_a_nan_command_is_dropped_and_counted(tmp_path: Path) -> None:
    from tether_world.rundir import RunDirectory

    doc = faulty({"use": "controllerkit:NaNAt", "params": {"ticks": [4]}})
    _, outcome = run_inprocess(parse_scenario(doc), RunDirectory.create(tmp_path))
    assert outcome.metrics["commands_dropped"] == 1 and outcome.metrics["controller_errors"] == 0
    dropped = [e for e in events(tmp_path) if e["kind"] == "command_dropped"]
    assert [(e["tick"], e["agent"], e["reason"]) for e in dropped] == [(4, "u3", "invalid_command")]


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
@pytest.mark.parametrize("flags", [(), ("--agents-per-process", "5", "--wire", "per-host")],
                         ids=["per-agent", "per-host"])
def test_distributed_controller_faults_equal_inprocess(tmp_path: Path,
                                                       flags: tuple[str, ...]) -> None:
    doc = faulty({"use": "controllerkit:RaiseAt", "params": {"ticks": [5, 6, 7]}})
    doc["agents"][8]["controller"] = {"use": "controllerkit:NaNAt", "params": {"ticks": [9]}}
    started = time.monotonic()
    out = run_document(doc, tmp_path, "--no-recorder", *flags)
    # Waiting for the 30 s deadline on 4 ticks would take 2 minutes.
    assert time.monotonic() - started < 60.0
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controller_errors"] == 3 and metrics["missed_deadlines"] == 0
    assert metrics["commands_dropped"] == 1
    kinds = [e["kind"] for e in events(out)]
    assert kinds.count("controller_error") == 1


def failed_runs(doc: dict[str, Any], tmp_path: Path) -> Iterator[tuple[Path, str]]:
    """`tether run` of ``doc``, distributed then in process: each must exit 1; (run
    directory, stderr) of each."""
    path = tmp_path / "s.json"
    path.write_text(json.dumps(doc))
    for mode in ((), ("--inprocess",)):
        out = tmp_path / f"run{len(mode)}"
        result = tether("run", str(path), "--out", str(out), "-q", "--no-recorder", *mode)
        assert result.returncode == 1, result.stderr
        yield out, result.stderr


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
def test_a_raising_controller_with_abort_stops_the_run(tmp_path: Path) -> None:
    doc = faulty({"use": "controllerkit:RaiseAt", "params": {"ticks": [3]}}, on_miss="abort")
    for out, _ in failed_runs(doc, tmp_path):
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] == "aborted" and metrics["ticks"] == 3


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
def test_a_constructor_that_raises_stops_the_run_before_tick_0(tmp_path: Path) -> None:
    for out, stderr in failed_runs(faulty({"use": "controllerkit:BadInit"}), tmp_path):
        assert "agent u3" in stderr and "no calibration for u3" in stderr
        assert not (out / "trajectory.npz").exists() or np.load(
            out / "trajectory.npz")["control"].shape[0] == 0
