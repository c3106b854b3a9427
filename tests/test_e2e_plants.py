"""A team of plants in a real distributed run: the built-in double integrator, a user's
plant from a pip-installed package (examples/controllers' ``drag-point``), an FMU built
here, and a single integrator running the paper's law, in one formation. The run equals
the in-process run bit for bit, the whole state too, on both wires; the recorded run
replays (each agent's velocity rebuilt from the recorded state)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fmukit import Fmus, fmu_plant
from runkit import assert_same_trajectory, run_document, tether

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> Fmus:
    return Fmus(tmp_path_factory.mktemp("fmus"))


def mixed_team(fmu: Path) -> dict[str, Any]:
    shape = {"d0": [0.0, 0.0], "d1": [1.0, 0.0], "u0": [1.0, 1.0], "u1": [0.0, 1.0],
             "f0": [0.5, 1.8], "s0": [-0.8, 0.5]}
    return {
        "name": "plant-team", "seed": 4, "time": {"dt": 0.05, "duration": 2.0},
        "world": {"workspace_radius": 10.0, "sensing_radius": 3.0},
        "task": {"kind": "formation", "shape": shape, "collision_buffer": 0.2,
                 "connectivity_buffer": 0.3,
                 "edges": [["d0", "d1"], ["d1", "u0"], ["u0", "u1"], ["u1", "d0"],
                           ["u0", "f0"], ["u1", "f0"], ["s0", "d0"], ["s0", "u1"]],
                 "controller": {"use": "damped-formation", "params": {"k_d": 1.5}}},
        "plants": {"drag": {"use": "drag-point", "params": {"drag": 0.4}}},
        "agents": [
            {"id": "d0", "dynamics": "double_integrator", "start": [0.3, -0.4],
             "start_state": {"vx": 0.2}},
            {"id": "d1", "dynamics": {"use": "double_integrator", "integrator": "rk4"},
             "start": [1.4, 0.2]},
            {"id": "u0", "dynamics": "drag", "start": [1.2, 1.3], "start_state": {"vy": -0.3}},
            {"id": "u1", "dynamics": "drag", "start": [-0.2, 1.1]},
            {"id": "f0", "dynamics": fmu_plant(fmu), "start": [0.6, 2.1],
             "start_state": {"vx": 0.1, "vy": 0.1}},
            {"id": "s0", "dynamics": "single_integrator", "start": [-1.0, 0.4],
             "controller": {"use": "formation"}},
        ]}


@pytest.mark.parametrize("flags", [
    pytest.param((), id="per-agent"),
    pytest.param(("--agents-per-process", "3", "--wire", "per-host"), id="per-host",
                 marks=pytest.mark.slow)])
def test_a_team_of_plants_runs_distributed_as_in_process(fmus: Fmus, tmp_path: Path,
                                                         flags: tuple[str, ...]) -> None:
    doc = mixed_team(fmus("ok", "3.0"))
    out = run_document(doc, tmp_path, "--no-recorder", *flags, timeout=300)
    assert_same_trajectory(out, doc)
    state = np.load(out / "trajectory.npz")["state"]
    assert np.isnan(state[:, 5, 3:]).all() and np.isfinite(state[:, :5]).all()
    assert np.abs(state[-1, 2, 3:] - state[0, 2, 3:]).max() > 1e-3  # the velocities move
    if not flags:
        replayed = tether("replay", str(out), "--agent", "d0,u0,f0,s0", timeout=120)
        assert replayed.returncode == 0, replayed.stdout + replayed.stderr


@pytest.mark.parametrize("flags", [(), ("--inprocess",)], ids=["live", "offline"])
def test_the_recording_draws_each_double_integrators_velocity(
        tmp_path: Path, flags: tuple[str, ...]) -> None:
    """world/map/agents/velocity: an arrow per agent and tick, the plant's (vx, vy) as in
    trajectory.npz, from the live states (StateMsg.own) and from a finished run."""
    import yaml
    from rerun.chunk import RrdReader

    from runkit import ROOT

    doc = yaml.safe_load((ROOT / "scenarios" / "double_integrator_formation.yaml").read_text())
    doc["time"]["duration"] = 0.5
    out = run_document(doc, tmp_path, *flags)
    state = np.load(out / "trajectory.npz")["state"]  # x, y, theta, vx, vy
    got: dict[int, np.ndarray] = {}
    for chunk in RrdReader(str(out / "recording.rrd")).stream():
        if chunk.entity_path != "/world/map/agents/velocity" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        vectors = next(c for c in batch.column_names if c.endswith("vectors"))
        for tick, v in zip(batch.column("tick").to_pylist(), batch.column(vectors).to_pylist(),
                           strict=True):
            got[tick] = np.array(v, dtype=np.float32)
    assert sorted(got) == list(range(len(state)))
    for k, v in got.items():
        assert v.tolist() == state[k, :, 3:5].astype(np.float32).tolist(), k
    assert np.abs(state[-1, :, 3:5] - state[0, :, 3:5]).max() > 0  # they change
