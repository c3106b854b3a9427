"""The append-only tick log: nothing computed is lost when a run dies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tether_core.errors import RunDirectoryError
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_world.recover import finish_from_log
from tether_world.rundir import RunDirectory
from tether_world.simulation import Simulation
from tether_world.ticklog import LOG_NAME, read_log


def scenario(duration: float = 3.0):  # type: ignore[no-untyped-def]
    return parse_scenario({
        "name": "log",
        "time": {"dt": 0.1, "duration": duration},
        "world": {"workspace_radius": 5.0, "sensing_radius": 2.0},
        "task": {"kind": "rendezvous", "informed": ["r0"]},
        "agents": [{"id": f"r{k}", "dynamics": "unicycle", "start": [0.5 * k, 0.1 * k, 0.3]}
                   for k in range(4)],
    })


def crashed_run(tmp_path: Path, ticks: int) -> Simulation:
    """A run that stops after ``ticks`` steps without closing its run directory."""
    from tether_agent.team import Team

    s = scenario()
    run = RunDirectory.create(tmp_path)
    run.write_scenario(s)
    sim = Simulation(s)
    team = Team(s, range(sim.n))
    run.log_state(sim)
    for _ in range(ticks):
        commands = [team.answer_one(k, r) for k, r in enumerate(sim.readings())]
        sim.step(np.array([c.control for c in commands]), np.array([c.phi for c in commands]))
        run.log_state(sim)
    return sim  # no write_arrays, no close: as if the process died here


def test_a_finished_run_removes_its_log(tmp_path: Path) -> None:
    run_inprocess(scenario(), RunDirectory.create(tmp_path))
    assert not (tmp_path / LOG_NAME).exists()
    assert (tmp_path / "trajectory.npz").exists()


def test_the_log_holds_every_state_up_to_the_crash(tmp_path: Path) -> None:
    sim = crashed_run(tmp_path, 12)
    log = read_log(tmp_path / LOG_NAME)
    expected = sim.trajectory()
    for key in ("t", "pose", "control", "phi"):
        assert getattr(log, key).tobytes() == expected[key].tobytes(), key
    assert log.series["fiedler"].tobytes() == sim.series.arrays()["fiedler"].tobytes()


def test_a_torn_last_record_is_ignored(tmp_path: Path) -> None:
    crashed_run(tmp_path, 5)
    with (tmp_path / LOG_NAME).open("ab") as f:
        f.write(b"\x01" * 17)  # the start of a record the process never finished
    assert len(read_log(tmp_path / LOG_NAME).t) == 6


def test_finish_writes_the_run_directory_from_the_log(tmp_path: Path) -> None:
    sim = crashed_run(tmp_path, 7)
    metrics = finish_from_log(tmp_path, "the world was killed")
    assert metrics["status"] == "crashed" and metrics["ticks"] == 7
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["pose"].tobytes() == sim.trajectory()["pose"].tobytes()
    assert json.loads((tmp_path / "metrics.json").read_text())["stop_reason"] == (
        "the world was killed")
    last = json.loads((tmp_path / "events.jsonl").read_text().splitlines()[-1])
    assert last["kind"] == "run_stop" and last["status"] == "crashed"
    assert not (tmp_path / LOG_NAME).exists()
    with pytest.raises(RunDirectoryError, match=r"no ticks\.log"):
        finish_from_log(tmp_path, "again")


def test_tether_finish_says_a_complete_directory_is_complete(tmp_path: Path) -> None:
    from runkit import tether

    crashed_run(tmp_path, 5)
    first = tether("finish", str(tmp_path))
    assert first.returncode == 0 and "finished from its tick log" in first.stdout
    again = tether("finish", str(tmp_path))  # as after Ctrl-C or a kill -9 of one of them
    assert again.returncode == 0, again.stderr
    assert "complete already (status crashed): nothing to finish" in again.stdout
    empty = tether("finish", str(tmp_path / "nothing"))
    assert empty.returncode == 2 and "not a run directory" in empty.stderr
