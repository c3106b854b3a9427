"""tether.envs.parallel_env: PettingZoo's own checks on three scenarios, seeded resets,
rewards and terminations, faults and noise, rendering, and the env's episode equal bit for
bit to the in-process run of the ``policy`` controller on the same seed."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import tether
import tether.envs as te
from learnkit import ACT, OBS, policy_document, random_mlp, rollout, same_bits, short
from scenkit import ROOT
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

SCENARIOS = ["unicycle_rendezvous", "uf_formation", "free"]


@pytest.mark.parametrize("name", SCENARIOS)
def test_pettingzoos_checks_pass(name: str) -> None:
    doc = short(name, 1.5)
    parallel_api_test(te.parallel_env(doc, observation=OBS), num_cycles=30)
    # the stricter AEC checks: observations in their space, dtypes, bools, key sets
    api_test(parallel_to_aec(te.parallel_env(doc, observation=OBS)), num_cycles=20)
    parallel_seed_test(lambda: te.parallel_env(doc, observation=OBS, starts="random"),
                       num_cycles=20)


def test_a_seeded_reset_gives_the_same_episode_and_reset_moves_on() -> None:
    doc = short("unicycle_rendezvous", 2.0)
    one, two = (te.parallel_env(doc, starts="random") for _ in range(2))
    mlp = random_mlp(te.Observation().size)
    a, _ = rollout(one, mlp.act, 7)
    b, _ = rollout(two, mlp.act, 7)
    same_bits(a, b)
    c, _ = rollout(two, mlp.act, 8)
    assert c["pose"][0].tobytes() != a["pose"][0].tobytes()  # another placement
    two.reset(seed=7)
    two.reset()  # the next seed
    assert two.scenario.seed == 8
    assert two.scenario.starts_array().tobytes() == c["pose"][0].tobytes()
    # the scenario's own starts: the seed moves the noise and faults only
    fixed = te.parallel_env(doc, seed=3)
    fixed.reset()
    assert fixed.scenario.seed == 3
    assert fixed.scenario.starts_array().tobytes() == \
        parse_scenario(doc).starts_array().tobytes()


def policy_file(tmp_path: Path, observation: te.Observation = OBS,
                action: te.Action = ACT, seed: int = 0) -> tuple[te.MLP, Path]:
    mlp = random_mlp(observation.size, seed=seed, out=action.size)
    return mlp, te.save_mlp(tmp_path / "policy.npz", mlp.layers, observation=observation,
                            action=action)


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_episode_is_the_inprocess_run_of_the_policy(tmp_path: Path, name: str) -> None:
    """Actions from the env's observations, applied by the env, against the policy
    controller reading the world's readings in `tether run --inprocess`'s loop."""
    mlp, path = policy_file(tmp_path)
    env = te.parallel_env(short(name, 4.0), observation=OBS, action=ACT, terminate_on=())
    expected, _ = rollout(env, mlp.act, 11)
    sim, outcome = run_inprocess(parse_scenario(policy_document(env, path)))
    assert outcome.status == "completed"
    same_bits(sim.trajectory(), expected)


def test_faults_noise_and_messages_apply_as_in_a_run(tmp_path: Path) -> None:
    """Sensor noise, a dropped reading, lost commands and neighbour messages that the policy
    sends and reads: the episode is still the in-process run, tick for tick."""
    doc = short("unicycle_rendezvous", 4.0)
    doc["noise"] = {"range_std": 0.02, "bearing_std": 0.01}
    window = {"from": 0.0, "to": 4.0}
    doc["faults"] = [
        {"kind": "drop_messages", "agent": "r2", "channel": "sensor", "probability": 0.3,
         **window},
        {"kind": "drop_messages", "agent": "r3", "channel": "command", "probability": 0.3,
         **window},
        {"kind": "drop_messages", "channel": "neighbour", "probability": 0.2, **window},
        {"kind": "delay", "agent": "r4", "ticks": 2, "from": 1.0, "to": 2.0}]
    observation = te.Observation(neighbors=3, obstacles=0, messages=2, frame="body")
    action = te.Action(messages=2)
    mlp, path = policy_file(tmp_path, observation, action, seed=2)
    env = te.parallel_env(doc, observation=observation, action=action, terminate_on=())
    blind = []
    obs, _ = env.reset(seed=4)
    ids = env.possible_agents
    heard = 0.0
    while env.agents:
        x = np.stack([obs[a] for a in ids])
        heard += x[:, [observation.slot * j + 5 + 2 for j in range(3)]].sum()
        obs, _, _, _, infos = env.step(dict(zip(ids, mlp.act(x), strict=True)))
        blind += [a for a in ids if infos[a].get("no_reading")]
    assert heard > 0 and "r2" in blind
    kinds = {e["kind"] for e in env.events}
    assert "fault_start" in kinds or "command_lost" in kinds or "deadline_missed" in kinds
    sim, _ = run_inprocess(parse_scenario(policy_document(env, path)))
    same_bits(sim.trajectory(), env.trajectory())


def test_a_nan_action_is_a_dropped_command(tmp_path: Path) -> None:
    env = te.parallel_env(short("unicycle_rendezvous", 1.0), terminate_on=())
    env.reset(seed=0)
    ids = env.possible_agents
    env.step(dict.fromkeys(ids, np.array([0.5, 0.1])))
    env.step({a: np.array([np.nan, 0.0]) if a == "r1" else np.array([0.5, 0.1]) for a in ids})
    control = env.trajectory()["control"]
    assert control[1, 1].tolist() == [0.5, 0.1]  # the miss policy: hold
    assert any(e["kind"] == "command_dropped" and e["agent"] == "r1" for e in env.events)


def test_rewards_and_terminations_of_a_formation() -> None:
    doc = short("uf_formation", 2.0)
    env = te.parallel_env(doc)
    env.reset()
    sim = env.sim
    task = sim.task_error
    # every agent one step toward where the formation law would take it: a smaller error
    law = run_inprocess(parse_scenario(doc))[0].trajectory()["control"][0]
    _, rewards, term, trunc, _ = env.step(dict(zip(env.possible_agents, law, strict=True)))
    assert sum(rewards.values()) > 0 and not any(term.values()) and not any(trunc.values())
    # drive a0 onto its nearest neighbour: a contact ends the episode, a0 pays for it
    env.reset()
    pos = env.sim.pose[:, :2]
    d = np.linalg.norm(pos - pos[0], axis=1)
    d[0] = np.inf
    j = int(np.argmin(d))
    actions = {a: np.zeros(2) for a in env.possible_agents}
    actions["a0" if "a0" in actions else env.possible_agents[0]] = \
        (pos[j] - pos[0]) / env.sim.dt
    env.action = te.Action(max_speed=100.0)  # (for this test: a jump in one step)
    env._low, env._high = -100.0 * np.ones_like(env._low), 100.0 * np.ones_like(env._high)
    _, rewards, term, _, _ = env.step(actions)
    first = env.possible_agents[0]
    assert all(term.values()) and env.agents == []
    assert rewards[first] < -9.0 and task.kind == "formation"


def test_a_broken_graph_ends_the_episode_and_a_user_reward_is_used() -> None:
    seen: list[tuple[int, int, str]] = []

    def reward(prev: te.State, now: te.State, agent: str) -> float:
        seen.append((prev.tick, now.tick, agent))
        return float(now.pose[now.agent_ids.index(agent), 0])

    env = te.parallel_env(short("unicycle_rendezvous", 5.0), reward=reward,
                          terminate_on=["disconnected"])
    env.reset(seed=0)
    ids = env.possible_agents
    steps = 0
    while env.agents:  # r0 drives off alone at full speed
        _, rewards, term, trunc, _ = env.step(
            {a: np.array([1.0, 0.0] if a == "r0" else [0.0, 0.0]) for a in ids})
        steps += 1
    assert all(term.values()) and not any(trunc.values()) and steps < 50
    assert rewards["r0"] == env.sim.pose[0, 0] and seen[-1][:2] == (steps - 1, steps)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(dict.fromkeys(ids, np.zeros(2)))
    with pytest.raises(ValueError, match="not one of"):
        te.parallel_env(short("unicycle_rendezvous", 1.0), terminate_on=["crash"])


def test_truncation_at_the_duration_with_the_last_states_observation() -> None:
    env = te.parallel_env(short("unicycle_rendezvous", 0.3), terminate_on=())
    env.reset(seed=0)
    for k in range(3):
        obs, _, term, trunc, _ = env.step(dict.fromkeys(env.possible_agents, np.zeros(2)))
        assert all(trunc.values()) == (k == 2) and not any(term.values())
    space = env.observation_space("r0")
    assert all(space.contains(o) for o in obs.values())


def test_a_users_encoder(tmp_path: Path) -> None:
    class Count:
        def bounds(self) -> tuple[np.ndarray, np.ndarray]:
            return np.zeros(1), np.full(1, 100.0)

        def encode(self, reading: tether.Reading, sensing_radius: float) -> np.ndarray:
            return np.array([float(len(reading.neighbor_ids))])

    env = te.parallel_env(short("unicycle_rendezvous", 1.0), observation=Count())
    obs, _ = env.reset(seed=0)
    pairs = env.sim.pairs[0]
    assert [obs[a][0] for a in env.possible_agents] == \
        np.bincount(pairs, minlength=6).astype(float).tolist()
    assert env.observation_space("r0").shape == (1,)


def test_render_gives_frames_that_follow_the_state() -> None:
    env = te.parallel_env(short("unicycle_rendezvous", 2.0), render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first is not None and first.dtype == np.uint8 and first.shape == (400, 400, 3)
    for _ in range(10):
        env.step(dict.fromkeys(env.possible_agents, np.array([1.0, 0.5])))
    later = env.render()
    assert later is not None and later.shape == first.shape
    assert (later != first).any()
    assert te.parallel_env(short("free", 1.0)).render() is None  # no render_mode


def test_the_env_pickles_for_vectorising_wrappers() -> None:
    env = te.parallel_env(short("uf_formation", 1.0), render_mode="rgb_array")
    env.reset(seed=1)
    env.render()
    copy: Any = pickle.loads(pickle.dumps(env))
    assert copy.agents == []
    obs, _ = copy.reset(seed=1)
    expected, _ = env.reset(seed=1)
    assert all(obs[a].tobytes() == expected[a].tobytes() for a in env.possible_agents)


def test_without_the_learn_extra_the_error_names_it() -> None:
    code = ("import sys; sys.modules['pettingzoo'] = None\n"
            "import tether.envs as te\n"
            "te.Observation()  # what needs NumPy only still works\n"
            "try:\n    te.parallel_env\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "learn" in out.stdout and "pettingzoo" in out.stdout
    assert "deploy/install.sh learn" in out.stdout


def double_integrators(seconds: float) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(
        (ROOT / "scenarios" / "double_integrator_formation.yaml").read_text())
    doc["time"]["duration"] = seconds
    return doc


def test_a_plug_in_plant_gets_its_bounds_and_its_own_state(tmp_path: Path) -> None:
    """A team of double integrators: the action box is the plant's own bounds (max_accel
    2), the observation ends with reading.own (the start velocities of d0), and the
    episode is the in-process run of the policy controller, bit for bit."""
    observation = te.Observation(neighbors=3, obstacles=0, own=("vx", "vy"))
    action = te.Action(max_control=0.5)
    mlp, path = policy_file(tmp_path, observation, action)
    env = te.parallel_env(double_integrators(2.0), observation=observation, action=action,
                          terminate_on=())
    box = env.action_space("d0")
    assert box.low.tolist() == [-2.0, -2.0] and box.high.tolist() == [2.0, 2.0]
    obs, _ = env.reset(seed=3)
    assert observation.names()[-2:] == ["own.vx", "own.vy"]
    assert obs["d0"][-2:].tolist() == [0.4, -0.2] and obs["d1"][-2:].tolist() == [0.0, 0.0]
    expected, seen = rollout(env, mlp.act, 3)
    assert np.abs(np.stack(seen)[1:, :, -2:]).max() > 0  # the velocities move
    sim, outcome = run_inprocess(parse_scenario(policy_document(env, path)))
    assert outcome.status == "completed"
    same_bits(sim.trajectory(), expected)


def test_a_users_reward_reads_the_plants_whole_state() -> None:
    def speed(prev: te.State, now: te.State, agent: str) -> float:
        assert prev.state is not None and now.state is not None
        k, vx = now.agent_ids.index(agent), now.state_names.index("vx")
        return float(now.state[k, vx] - prev.state[k, vx])

    env = te.parallel_env(double_integrators(1.0), reward=speed, terminate_on=())
    env.reset(seed=1)
    _, rewards, *_ = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    # vx' = vx + dt * ax (dt 0.05): every agent's vx grew by 0.05
    assert rewards == pytest.approx({a: 0.05 for a in env.possible_agents})
