"""The world's simulation: edge-break events, the broken-constraint rule, run directory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tether_agent.team import Team
from tether_core.controllers import Command
from tether_core.errors import SimulationError
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_world.rundir import RunDirectory
from tether_world.simulation import Simulation


def pair_scenario(duration: float = 1.0) -> dict:  # type: ignore[type-arg]
    return {
        "name": "pair",
        "time": {"dt": 0.1, "duration": duration},
        "world": {"workspace_radius": 10.0, "sensing_radius": 2.0, "obstacles": [[0.5, 1.0]]},
        "task": {"kind": "formation", "shape": {"a0": [0, 0], "a1": [1, 0], "a2": [0, 1]},
                 "edges": [["a0", "a1"], ["a0", "a2"]]},
        "agents": [
            {"id": "a0", "dynamics": "single_integrator", "start": [0.0, 0.0]},
            {"id": "a1", "dynamics": "single_integrator", "start": [1.5, 0.0]},
            {"id": "a2", "dynamics": "single_integrator", "start": [0.0, 1.2]},
        ],
    }


def test_edge_break_and_restore_events() -> None:
    sim = Simulation(parse_scenario(pair_scenario()))
    events = sim.step(np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 0.0]]))  # a1 to 1.9: still seen
    assert events == []
    events = sim.step(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.0]]))  # a1 to 2.1
    assert [e["kind"] for e in events] == ["edge_break"]
    assert events[0]["agents"] == ["a0", "a1"] and events[0]["tick"] == 2
    # a0 cannot see its formation neighbour: b_01 = 0, phi = 1, it holds still.
    reading = sim.readings()[0]
    command = Team(sim.scenario, [0]).answer_one(0, reading)
    assert isinstance(command, Command)
    assert command.phi == 1.0
    assert command.control == (0.0, 0.0)
    events = sim.step(np.array([[0.0, 0.0], [-3.0, 0.0], [0.0, 0.0]]))
    assert [e["kind"] for e in events] == ["edge_restore"]
    assert sim.metrics()["edges_broken"] == 1


def test_step_rejects_bad_commands() -> None:
    sim = Simulation(parse_scenario(pair_scenario()))
    with pytest.raises(SimulationError, match="finite"):
        sim.step(np.array([[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(SimulationError, match="3 finite pairs"):
        sim.step(np.zeros((2, 2)))


def test_run_directory_contents(tmp_path: Path) -> None:
    scenario = parse_scenario(pair_scenario(duration=2.0))
    run = RunDirectory.create(tmp_path / "run")
    _sim, _outcome = run_inprocess(scenario, run)
    d = tmp_path / "run"
    traj = np.load(d / "trajectory.npz")
    assert traj["t"].shape == (21,) and traj["pose"].shape == (21, 3, 3)
    assert traj["control"].shape == (20, 3, 2) and list(traj["agent_ids"]) == ["a0", "a1", "a2"]
    np.testing.assert_array_equal(traj["t"], np.arange(21) * 0.1)
    # pose[k + 1] = pose[k] + dt * control[k] for single integrators
    np.testing.assert_array_equal(
        traj["pose"][1:, :, :2], traj["pose"][:-1, :, :2] + 0.1 * traj["control"]
    )
    series = np.load(d / "metrics.npz")
    assert series["fiedler"].shape == (21,)
    metrics = json.loads((d / "metrics.json").read_text())
    for key in ("ticks", "sim_time", "wall_time_s", "ticks_per_s", "fiedler_min",
                "connected_throughout", "edges_broken", "min_pair_distance",
                "min_obstacle_distance", "final_error", "converged", "missed_deadlines"):
        assert key in metrics
    assert metrics["ticks"] == 20 and metrics["status"] == "completed"
    resolved = json.loads((d / "scenario.json").read_text())
    assert resolved["task"]["alpha"] == 1.5 and resolved["agents"][0]["start"] == [0.0, 0.0]
    kinds = [json.loads(line)["kind"] for line in (d / "events.jsonl").read_text().splitlines()]
    assert kinds[0] == "run_start" and kinds[-1] == "run_stop"


def test_refuses_to_overwrite_a_run(tmp_path: Path) -> None:
    from tether_core.errors import RunDirectoryError

    run_inprocess(parse_scenario(pair_scenario()), RunDirectory.create(tmp_path))
    with pytest.raises(RunDirectoryError, match="already holds a run"):
        RunDirectory.create(tmp_path)
    RunDirectory.create(tmp_path, force=True).close()
