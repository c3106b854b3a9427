"""The observation encoding, the action clip and the policy files (tether_learn): the layout
on readings made by hand, the same bits for an agent alone and in any batch, the NumPy MLP
row by row, ONNX models against it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import tether
import tether.envs as te
from learnkit import OBS, random_mlp, short
from tether_agent.api import Batch
from tether_core.errors import InputError
from tether_core.reading import from_readings
from tether_learn.observation import rows_of_batch
from tether_schemas.loading import parse_scenario
from tether_world.simulation import Simulation


def reading(rel: list[list[float]], heading: float = 0.0, headings: list[float] | None = None,
            obstacles: list[list[float]] | None = None, position: list[float] | None = None,
            messages: dict[str, object] | None = None) -> tether.Reading:
    ids = tuple(f"n{k}" for k in range(len(rel)))
    return tether.Reading(
        tick=0, t=0.0, neighbor_ids=ids, neighbor_rel=np.array(rel, dtype=float).reshape(-1, 2),
        neighbor_heading=np.array(headings or [0.0] * len(rel)),
        obstacle_rel=np.array(obstacles or [], dtype=float).reshape(-1, 2),
        boundary=np.array([3.0, -4.0]), heading=heading,
        position=None if position is None else np.array(position), messages=messages or {})


def test_the_layout_on_a_reading_made_by_hand() -> None:
    spec = te.Observation(neighbors=2, obstacles=1)
    row = spec.encode(reading([[1.0, 0.0], [0.0, 0.5], [-2.0, 0.0]], headings=[0.0, 0.5, 1.0],
                              obstacles=[[0.0, 1.0]]), 2.0)
    assert row.shape == (1, spec.size) and spec.size == len(spec.names()) == 2 * 5 + 3 + 7
    values = dict(zip(spec.names(), row[0].tolist(), strict=True))
    # nearest first: (0, 0.5) then (1, 0); (-2, 0) is the third and left out
    assert (values["neighbor0.x"], values["neighbor0.y"]) == (0.0, 0.25)
    assert (values["neighbor0.cos"], values["neighbor0.sin"]) == (math.cos(0.5), math.sin(0.5))
    assert (values["neighbor1.x"], values["neighbor1.y"], values["neighbor1.present"]) \
        == (0.5, 0.0, 1.0)
    assert (values["obstacle0.x"], values["obstacle0.y"], values["obstacle0.present"]) \
        == (0.0, 0.5, 1.0)
    assert (values["boundary.x"], values["boundary.y"]) == (1.5, -2.0)
    assert (values["heading.cos"], values["heading.sin"]) == (1.0, 0.0)
    assert (values["position.x"], values["position.y"], values["informed"]) == (0.0, 0.0, 0.0)
    # fewer neighbours than slots: zeros, "present" 0
    alone = dict(zip(spec.names(), spec.encode(reading([]), 2.0)[0].tolist(), strict=True))
    assert all(alone[f"neighbor{j}.{f}"] == 0.0 for j in (0, 1)
               for f in ("x", "y", "cos", "sin", "present"))


def test_ties_go_in_agent_order_and_lengths_are_clipped() -> None:
    spec = te.Observation(neighbors=2, obstacles=0, clip=1.5)
    row = spec.encode(reading([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0]], position=[9.0, -9.0]), 2.0)
    values = dict(zip(spec.names(), row[0].tolist(), strict=True))
    assert (values["neighbor0.x"], values["neighbor0.y"]) == (0.0, 0.5)  # n0 before n1
    assert (values["neighbor1.x"], values["neighbor1.y"]) == (0.5, 0.0)
    assert (values["position.x"], values["position.y"], values["informed"]) == (1.5, -1.5, 1.0)
    low, high = spec.bounds()
    assert np.all(row >= low) and np.all(row <= high)
    # forty neighbours, twenty of them at exactly the nearest distance: the first six of
    # those, in agent order (an unstable sort would take others)
    ring = [[2.0, 0.0], [0.0, 1.0], [-2.0, 0.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]] * 7
    wide = te.Observation(neighbors=6, obstacles=0)
    got = wide.encode(reading(ring[:40]), 1.0)[0]
    nearest = [p for p in ring[:40] if abs(p[0]) + abs(p[1]) == 1.0][:6]
    assert got[: 6 * 5].reshape(6, 5)[:, :2].tolist() == nearest


def test_the_body_frame_turns_every_vector_by_the_heading() -> None:
    spec = te.Observation(neighbors=1, obstacles=1, frame="body")
    theta = math.pi / 2  # facing +y: a neighbour at world (0, 1) is straight ahead
    values = dict(zip(spec.names(), spec.encode(reading(
        [[0.0, 1.0]], heading=theta, obstacles=[[-1.0, 0.0]], position=[1.0, 0.0]),
        1.0)[0].tolist(), strict=True))
    assert values["neighbor0.x"] == pytest.approx(1.0) and abs(values["neighbor0.y"]) < 1e-15
    assert values["obstacle0.x"] == pytest.approx(0.0, abs=1e-15)
    assert values["obstacle0.y"] == pytest.approx(1.0)  # on the left
    assert values["position.x"] == pytest.approx(0.0, abs=1e-15)
    assert values["position.y"] == pytest.approx(-1.0)


def test_messages_go_in_their_senders_slot() -> None:
    spec = te.Observation(neighbors=2, obstacles=0, messages=2)
    row = spec.encode(reading([[0.0, 1.0], [0.0, 0.5]],
                              messages={"n0": [0.25, -0.5], "n1": "not numbers"}), 2.0)
    values = dict(zip(spec.names(), row[0].tolist(), strict=True))
    assert values["neighbor0.heard"] == 0.0  # n1 (nearest) sent a string
    assert (values["neighbor1.message0"], values["neighbor1.message1"],
            values["neighbor1.heard"]) == (0.25, -0.5, 1.0)


@pytest.mark.parametrize(("name", "frame"), [("uf_formation", "world"),
                                             ("unicycle_rendezvous", "body")])
def test_a_batch_row_is_the_bits_of_the_agent_alone(name: str, frame: str) -> None:
    """Encoded from the world's batch (the environment, a host's step_batch), from the
    batch's Reading (step in a host) and from the plain reading a process decodes off the
    bus: the same float64s, at every state of a run that moves."""
    scenario = parse_scenario(short(name, 3.0))
    sim = Simulation(scenario)
    spec = te.Observation(neighbors=4, obstacles=2, frame=frame)
    r_s = scenario.world.sensing_radius
    rng = np.random.default_rng(1)
    index = {a: k for k, a in enumerate(sim.agent_ids)}
    for _ in range(10):
        batch = sim.read_batch()
        rows = spec.encode_batch(batch, r_s)
        public = Batch(batch, sim.agent_ids)
        plain = batch.readings(sim.agent_ids)
        for k in range(sim.n):
            assert spec.encode(public.reading(k), r_s).tobytes() == rows[k : k + 1].tobytes()
            assert spec.encode(tether.Reading.of(plain[k]), r_s).tobytes() \
                == rows[k : k + 1].tobytes()
        rebuilt = spec.encode_batch(from_readings(plain, range(sim.n), index), r_s)
        assert rebuilt.tobytes() == rows.tobytes()
        sub = spec.encode_batch(batch.rows(2, 5), r_s)
        assert sub.tobytes() == rows[2:5].tobytes()
        sim.step(rng.uniform(-0.5, 0.5, (sim.n, 2)))
    assert rows_of_batch(batch).neighbor_rel.shape[1] == 2


def test_the_mlp_row_is_the_same_bits_alone_or_in_any_batch() -> None:
    mlp = random_mlp(OBS.size, hidden=64, seed=3)
    x = np.random.default_rng(0).normal(0.0, 2.0, (257, OBS.size))
    whole = mlp.act(x)
    for r in range(0, len(x), 7):
        assert mlp.act(x[r]).tobytes() == whole[r : r + 1].tobytes()
    assert mlp.act(x[5:40]).tobytes() == whole[5:40].tobytes()
    # and it is the MLP it says: tanh between layers, linear output
    (w0, b0), (w1, b1) = mlp.layers
    np.testing.assert_allclose(whole, np.tanh(x @ w0 + b0) @ w1 + b1, rtol=1e-12, atol=1e-12)


def test_save_and_load_keep_the_bits_and_the_encoding(tmp_path: Path) -> None:
    mlp = random_mlp(OBS.size)
    action = te.Action(max_speed=0.5)
    path = te.save_mlp(tmp_path / "p", mlp.layers, observation=OBS, action=action)
    assert path.name == "p.npz"
    back = te.load_mlp(path)
    assert back.meta == {"observation": OBS.model_dump(mode="json"),
                         "action": action.model_dump(mode="json")}
    assert all(a.tobytes() == b.tobytes() for la, lb in zip(mlp.layers, back.layers, strict=True)
               for a, b in zip(la, lb, strict=True))
    assert te.MLP.from_flat(mlp.flat(), mlp.sizes).flat().tobytes() == mlp.flat().tobytes()


def test_bad_policy_files_say_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        te.load_policy(tmp_path / "none.npz")
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot be read"):
        te.load_policy(tmp_path / "x.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(InputError, match="not a policy written by"):
        te.load_policy(tmp_path / "other.npz")
    with pytest.raises(InputError, match="takes 4 inputs, and layer 0 gives 3"):
        te.save_mlp(tmp_path / "bad.npz", [(np.zeros((2, 3)), np.zeros(3)),
                                           (np.zeros((4, 2)), np.zeros(2))])
    with pytest.raises(InputError, match="NaN"):
        te.save_mlp(tmp_path / "nan.npz", [(np.full((2, 2), np.nan), np.zeros(2))])
    with pytest.raises(InputError, match=r"is a \.npz"):
        te.load_policy(tmp_path / "p.pt")


def test_the_action_clip_per_dynamics() -> None:
    action = te.Action(max_speed=0.5, max_turn_rate=1.5, reverse=False, messages=1)
    low, high = action.bounds("unicycle")
    assert low.tolist() == [0.0, -1.5, -1.0] and high.tolist() == [0.5, 1.5, 1.0]
    low, high = action.bounds("single_integrator")
    assert low.tolist() == [-0.5, -0.5, -1.0]
    got = action.clip(np.array([[2.0, -2.0, 0.3], [np.nan, 0.1, 5.0]]), low, high)
    assert got[0].tolist() == [0.5, -0.5, 0.3] and math.isnan(got[1, 0])
    # any other plant: its own finite bounds, else +-max_control
    low, high = action.bounds("double_integrator", ((-2.0, 2.0), (-math.inf, math.inf)))
    assert low.tolist() == [-2.0, -1.0, -1.0] and high.tolist() == [2.0, 1.0, 1.0]


@pytest.mark.parametrize(("dtype", "tolerance"), [(np.float64, 1e-13), (np.float32, 1e-5)])
def test_an_onnx_mlp_agrees_with_the_numpy_one(tmp_path: Path, dtype: type,
                                               tolerance: float) -> None:
    mlp = random_mlp(OBS.size, hidden=32, seed=4)
    path = te.save_onnx(tmp_path / "p.onnx", mlp.layers, observation=OBS, dtype=dtype)
    model = te.load_policy(path)
    assert model.meta == {"observation": OBS.model_dump(mode="json")}
    assert (model.in_size, model.out_size) == (OBS.size, 2)
    x = np.random.default_rng(5).normal(0.0, 2.0, (500, OBS.size))
    got = model.act(x)
    assert got.dtype == np.float64 and got.shape == (500, 2)
    assert np.abs(got - mlp.act(x)).max() < tolerance
    # one row at a time, so a row's answer does not depend on the batch
    assert model.act(x[7]).tobytes() == got[7:8].tobytes()
