"""Plants (docs/dynamics.md): the built-ins against closed forms and against today's
integrator bit for bit, RK4 to its order, saturation, the scenario's plant sections, the
agent's own state in readings, on both wires and in the run's arrays."""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any

import numpy as np
import pytest

import tether
from tether_agent.api import Batch, Reading
from tether_agent.registry import choices
from tether_bus.agentwire import reading_from, reading_of, sensor_payload
from tether_bus.codec import decode, pack, unpack
from tether_bus.hostwire import batch_from, host_sensor_message
from tether_campaign.grid import cell_document, cells
from tether_core.dynamics import euler_step
from tether_core.errors import ScenarioError
from tether_core.plants import DoubleIntegrator, SingleIntegrator, Unicycle
from tether_export.rundata import load_run
from tether_export.to_parquet import trajectory_table
from tether_orchestrator.inprocess import run_inprocess
from tether_recorder.scene import Scene
from tether_schemas.loading import parse_scenario
from tether_schemas.wire import HostSensorMsg, SensorMsg
from tether_world.rundir import RunDirectory
from tether_world.runread import read_run
from tether_world.simulation import Simulation
from tether_world.ticklog import read_log

RNG = np.random.default_rng(22)


def free_doc(agents: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "name": "plants", "time": {"dt": 0.1, "duration": 1.0},
        "world": {"workspace_radius": 50.0, "sensing_radius": 5.0},
        "task": {"kind": "free", "controller": {"use": "tests_hold:Hold"}},
        "agents": agents}
    doc.update(extra)
    return doc


def problems(doc: dict[str, Any]) -> dict[str, str]:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(doc)
    return {p.path: p.message for p in err.value.problems}


def run(doc: dict[str, Any], control: np.ndarray) -> dict[str, np.ndarray]:
    """The trajectory of ``doc`` under the commands control[k] (N, 2), in the world."""
    sim = Simulation(parse_scenario(doc))
    for u in control:
        sim.step(u)
    sim.close()
    return sim.trajectory()


# -- the built-ins --------------------------------------------------------------------


def test_the_paper_plants_step_as_euler_step_did_bit_for_bit() -> None:
    pose = RNG.normal(size=(40, 3))
    unicycle = RNG.random(40) < 0.5
    pose[~unicycle, 2] = 0.0
    control = RNG.normal(size=(40, 2))
    want = euler_step(pose, control, unicycle, 0.1)
    got = pose.copy()
    for cls, rows in ((SingleIntegrator, ~unicycle), (Unicycle, unicycle)):
        got[rows] = cls(cls.Params()).advance(pose[rows], control[rows], 0.1)
    assert got.tobytes() == want.tobytes()


def test_double_integrator_euler_and_rk4_against_the_closed_form() -> None:
    # constant acceleration: RK4 is exact (a polynomial of degree 2), Euler is its
    # recursion x_k = x0 + k dt v0 + dt^2 a k (k - 1) / 2
    p0, v0, a = np.array([1.0, -2.0]), np.array([0.3, 0.7]), np.array([-0.4, 0.25])
    dt, k = 0.05, 200
    state = np.array([[*p0, 0.0, *v0]])
    plant = {name: DoubleIntegrator(DoubleIntegrator.Params(), integrator=name)
             for name in ("euler", "rk4")}
    got = {name: state.copy() for name in plant}
    for _ in range(k):
        for name, model in plant.items():
            got[name] = model.advance(got[name], a[None, :], dt)
    t = k * dt
    np.testing.assert_allclose(got["rk4"][0, [0, 1]], p0 + v0 * t + 0.5 * a * t * t,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["euler"][0, [0, 1]],
                               p0 + k * dt * v0 + dt * dt * a * k * (k - 1) / 2, rtol=0, atol=1e-12)
    for name in plant:
        np.testing.assert_allclose(got[name][0, [3, 4]], v0 + a * t, rtol=0, atol=1e-12)
        assert got[name][0, 2] == 0.0


def circle(x0: float, y0: float, th0: float, v: float, w: float, t: float) -> np.ndarray:
    """The unicycle's closed form under constant v, w: an arc of radius v / w."""
    th = th0 + w * t
    return np.array([x0 + v / w * (math.sin(th) - math.sin(th0)),
                     y0 - v / w * (math.cos(th) - math.cos(th0)),
                     math.atan2(math.sin(th), math.cos(th))])


def unicycle_error(dt: float, integrator: str, t: float = 4.0) -> float:
    model = Unicycle(Unicycle.Params(), integrator=integrator)
    state = np.array([[0.5, -0.2, 0.3]])
    u = np.array([[1.2, 0.8]])
    for _ in range(round(t / dt)):
        state = model.advance(state, u, dt)
    return float(np.abs(state[0] - circle(0.5, -0.2, 0.3, 1.2, 0.8, t)).max())


def test_rk4_converges_to_its_order_and_euler_to_its_own() -> None:
    rk4 = [unicycle_error(dt, "rk4") for dt in (0.2, 0.1, 0.05)]
    euler = [unicycle_error(dt, "euler") for dt in (0.2, 0.1, 0.05)]
    for coarse, fine in itertools.pairwise(rk4):
        assert 13.0 < coarse / fine < 19.0  # 2^4 when dt halves
    for coarse, fine in itertools.pairwise(euler):
        assert 1.7 < coarse / fine < 2.3  # 2^1
    assert rk4[-1] < 1e-6


def test_the_limited_unicycle_saturates_and_follows_its_arc() -> None:
    doc = free_doc([{"id": "u0", "start": [0.5, -0.2, 0.3], "dynamics": {
        "use": "unicycle", "integrator": "rk4",
        "params": {"max_speed": 1.2, "max_turn_rate": 0.8}}}])
    doc["time"] = {"dt": 0.01, "duration": 4.0}
    far = run(doc, np.tile([[5.0, 3.0]], (400, 1, 1)))  # beyond both limits
    at = run(doc, np.tile([[1.2, 0.8]], (400, 1, 1)))
    assert far["pose"].tobytes() == at["pose"].tobytes()
    assert far["control"][0, 0].tolist() == [5.0, 3.0]  # the record is the command
    np.testing.assert_allclose(at["pose"][-1, 0], circle(0.5, -0.2, 0.3, 1.2, 0.8, 4.0),
                               rtol=0, atol=1e-9)
    low = run(doc, np.tile([[-5.0, -3.0]], (400, 1, 1)))
    np.testing.assert_allclose(low["pose"][-1, 0], circle(0.5, -0.2, 0.3, -1.2, -0.8, 4.0),
                               rtol=0, atol=1e-9)


# -- the scenario -----------------------------------------------------------------------


def test_a_team_of_plants_gets_one_state_and_the_paper_strings_keep_theirs() -> None:
    doc = free_doc([
        {"id": "s0", "dynamics": "single_integrator", "start": [0.0, 0.0]},
        {"id": "u0", "dynamics": "unicycle", "start": [1.0, 0.0, 0.5]},
        {"id": "d0", "dynamics": "point", "start": [2.0, 0.0], "start_state": {"vy": 0.5}},
        {"id": "d1", "dynamics": {"use": "double_integrator"}, "start": [3.0, 0.0]}],
        plants={"point": {"use": "double_integrator", "params": {"max_accel": 1.0}}})
    s = parse_scenario(doc)
    assert s.state_names == ("x", "y", "theta", "vx", "vy")
    start = s.start_states()
    assert np.isnan(start[:2, 3:]).all() and start[2, 3:].tolist() == [0.0, 0.5]
    assert start[3, 3:].tolist() == [0.0, 0.0]
    assert [s.plant(i).kind for i in range(4)] == ["single_integrator", "unicycle",
                                                    "double_integrator", "double_integrator"]
    traj = run(doc, np.tile([[1.0, 2.0]], (10, 4, 1)))
    assert list(traj["state_names"]) == ["x", "y", "theta", "vx", "vy"]
    assert traj["state"].shape == (11, 4, 5)
    assert traj["state"][:, :, :3].tobytes() == traj["pose"].tobytes()
    # max_accel 1: (1, 2) is (1, 1), from the start velocity (0, 0.5)
    np.testing.assert_allclose(traj["state"][-1, 2, 3:], [1.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(traj["state"][-1, 3, 3:], [1.0, 2.0], atol=1e-12)
    only_paper = free_doc([{"id": "s0", "dynamics": "single_integrator", "start": [0, 0]}])
    assert "state" not in run(only_paper, np.zeros((10, 1, 2)))


def test_the_scenario_says_what_is_wrong_with_a_plant() -> None:
    doc = free_doc([
        {"id": "a0", "dynamics": "no_such_plant", "start": [0.0, 0.0]},
        {"id": "a1", "dynamics": {"use": "double_integrator", "params": {"max_accel": -1}},
         "start": [1.0, 0.0]},
        {"id": "a2", "dynamics": "double_integrator", "start": [2.0, 0.0, 0.1]},
        {"id": "a3", "dynamics": "double_integrator", "start": [3.0, 0.0],
         "start_state": {"omega": 1.0}},
        {"id": "a4", "dynamics": {"use": "fmu", "integrator": "rk4", "params": {
            "path": "x.fmu", "inputs": {"ax": "ax", "ay": "ay"}, "outputs": {"x": "x", "y": "y"}}},
         "start": [4.0, 0.0]},
        {"id": "a5", "dynamics": "unicycle", "start": [5.0, 0.0, 0.0]}],
        plants={"unicycle": {"use": "double_integrator"}})
    found = problems(doc)
    assert "not an installed plant" in found["agents[0].dynamics"]
    assert "greater than 0" in found["agents[1].dynamics.params.max_accel"]
    assert "expected 2 numbers [x, y] for a double_integrator" in found["agents[2].start"]
    assert "no state 'omega'" in found["agents[3].start_state.omega"]
    assert "steps itself" in found["agents[4].dynamics.integrator"]
    assert "built-in plant" in found["plants.unicycle"]
    typos = free_doc([{"id": "a0", "dynamics": {"use": "unicycle", "integrater": "rk4"},
                       "start": [0.0, 0.0, 0.0]},
                      {"id": "a1", "dynamics": 5, "start": [1.0, 0.0]}],
                     plants={"p": {"use": "unicycle", "parms": {}}})
    found = problems(typos)  # one branch of the union, and no branch name in the path
    assert "did you mean 'integrator'?" in found["agents[0].dynamics.integrater"]
    assert "expected a plant's name" in found["agents[1].dynamics"]
    assert "did you mean 'params'?" in found["plants.p.parms"]
    assert len(found) == 3


def test_a_controller_is_refused_for_another_plant() -> None:
    doc = free_doc([{"id": "a0", "dynamics": "double_integrator", "start": [0.0, 0.0]}])
    doc["task"] = {"kind": "formation", "shape": {"a0": [0.0, 0.0]}}
    with pytest.raises(ScenarioError) as err:
        choices(parse_scenario(doc))
    assert "formation is for single_integrator agents, and a0 is a double_integrator" in str(
        err.value)
    formation = copy.deepcopy(doc)
    formation["agents"][0]["dynamics"] = "single_integrator"
    formation["task"]["controller"] = {"use": "damped-formation"}
    with pytest.raises(ScenarioError, match="damped-formation is for double_integrator or "
                       "drag-point agents"):
        choices(parse_scenario(formation))


# -- the agent's own state: readings, wires, run directory ----------------------------------


def di_team() -> dict[str, Any]:
    return free_doc([
        {"id": "a0", "dynamics": "double_integrator", "start": [0.0, 0.0],
         "start_state": {"vx": 0.25, "vy": -1.5}},
        {"id": "a1", "dynamics": "single_integrator", "start": [1.0, 0.0]},
        {"id": "a2", "dynamics": {"use": "drag-point", "params": {"drag": 0.3}},
         "start": [0.0, 1.0], "start_state": {"vx": 1.0 / 3.0}}])


def test_own_state_reaches_only_its_agent_and_crosses_both_wires_exactly() -> None:
    sim = Simulation(parse_scenario(di_team()))
    sim.step(np.array([[0.1, 0.2], [1.0, 1.0], [-0.3, 0.7]]))
    batch = sim.read_batch()
    readings = batch.readings(sim.agent_ids)
    vx0, vy0 = sim.state[0, 3:].tolist()
    assert readings[0].own == {"vx": vx0, "vy": vy0}
    assert readings[1].own == {}  # a single integrator has none
    assert set(readings[2].own) == {"vx", "vy"}
    public = [Reading.of(r) for r in readings]
    assert public == [Batch(batch, sim.agent_ids).reading(r) for r in range(3)]
    assert dict(public[0].own) == {"vx": vx0, "vy": vy0}
    with pytest.raises(TypeError):
        public[0].own["vx"] = 0.0  # type: ignore[index]
    for r in readings:  # per-agent wire: the fast path and pydantic's give the same
        payload = sensor_payload(r)
        assert ("own" in unpack(payload)) == bool(r.own)  # absent for the paper's plants
        assert reading_of(payload) == r
        assert Reading.of(reading_from(decode(payload, SensorMsg))) == Reading.of(r)
    back = batch_from(decode(pack(host_sensor_message(batch)), HostSensorMsg), 3)
    assert back.readings(sim.agent_ids) == readings  # per-host wire
    sim.close()


def test_the_run_directory_and_the_tick_log_keep_the_whole_state(tmp_path: Any) -> None:
    plain = Simulation(parse_scenario(di_team()))
    for _ in range(10):
        plain.step(np.array([[0.1, 0.2], [1.0, 1.0], [-0.3, 0.7]]))
    directory = RunDirectory.create(tmp_path / "run")
    directory.write_scenario(plain.scenario)
    log = Simulation(parse_scenario(di_team()), history=False)
    directory.log_state(log)
    for _ in range(10):
        log.step(np.array([[0.1, 0.2], [1.0, 1.0], [-0.3, 0.7]]))
        directory.log_state(log)
    records = read_log(tmp_path / "run" / "ticks.log")
    assert records.trajectory()["state"].tobytes() == plain.trajectory()["state"].tobytes()
    directory.write_results(log, {})
    stored = read_run(tmp_path / "run")
    assert stored.state.tobytes() == plain.trajectory()["state"].tobytes()
    assert stored.state_names == ("x", "y", "theta", "vx", "vy")
    table = trajectory_table(load_run(tmp_path / "run"))  # tether export --format parquet
    vx = np.array(table.column("vx").to_pylist()).reshape(11, 3)
    assert vx.tobytes() == plain.trajectory()["state"][:, :, 3].tobytes()


def test_a_controller_reads_its_velocity_in_process(tmp_path: Any) -> None:
    doc = {
        "name": "di-formation", "time": {"dt": 0.05, "duration": 10.0},
        "world": {"workspace_radius": 10.0, "sensing_radius": 3.0},
        "task": {"kind": "formation", "shape": {"a": [0.0, 0.0], "b": [1.0, 0.0]},
                 "edges": [["a", "b"]], "controller": {"use": "damped-formation"}},
        "agents": [{"id": "a", "dynamics": "double_integrator", "start": [0.0, 0.5],
                    "start_state": {"vx": 1.0}},
                   {"id": "b", "dynamics": "double_integrator", "start": [1.5, -0.5]}]}
    sim, outcome = run_inprocess(parse_scenario(doc))
    assert outcome.metrics["converged"]
    # the damping is what stops the pair: the mean velocity decays from 0.5 m/s
    assert np.abs(sim.state[:, 3:]).max() < 1e-3
    undamped = copy.deepcopy(doc)
    undamped["task"]["controller"]["params"] = {"k_d": 1e-9}
    sim, outcome = run_inprocess(parse_scenario(undamped))
    assert not outcome.metrics["converged"]


def test_the_public_api_has_the_plants() -> None:
    assert issubclass(tether.DoubleIntegrator, tether.Dynamics)
    assert tether.Unicycle.heading and not tether.SingleIntegrator.heading
    assert tether.DoubleIntegrator(tether.DoubleIntegrator.Params()).own() == ("vx", "vy")


def test_a_campaign_varies_a_plant_and_the_scene_knows_its_heading() -> None:
    base = free_doc([{"id": f"a{k}", "dynamics": "point", "start": [float(k), 0.0]}
                     for k in range(3)], plants={"point": {"use": "double_integrator"}})
    grid = {"plants.point.params.max_accel": [0.5, 2.0]}
    bounds = [parse_scenario(cell_document(base, cell)).plant(2).bounds()
              for cell in cells(grid)]
    assert bounds == [((-0.5, 0.5), (-0.5, 0.5)), ((-2.0, 2.0), (-2.0, 2.0))]
    limited = free_doc([{"id": "u0", "start": [0.0, 0.0, 0.0],
                         "dynamics": {"use": "unicycle", "params": {"max_speed": 1.0}}}])
    assert Scene.from_scenario(parse_scenario(limited)).unicycle.tolist() == [True]  # arrows

