"""A policy trained in process runs distributed with the same actions, bit for bit: the
environment's episode of a seed against `tether run` of that episode's scenario with the
``policy`` controller, one agent per process, agent hosts, the per-host wire (neighbour
messages sent by the policy included); and the example's trainer, as a tiny smoke run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tether.envs as te
from learnkit import policy_document, random_mlp, rollout, same_bits, short
from runkit import ROOT, run_document

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]


@pytest.mark.parametrize("flags", [(), ("--agents-per-process", "3"),
                                   ("--agents-per-process", "3", "--wire", "per-host")])
def test_the_distributed_run_takes_the_envs_actions(tmp_path: Path, flags: tuple[str, ...]
                                                    ) -> None:
    messages = "per-host" in flags
    observation = te.Observation(neighbors=3, obstacles=0, frame="body",
                                 messages=2 if messages else 0)
    action = te.Action(messages=2 if messages else 0)
    mlp = random_mlp(observation.size, seed=9, out=action.size)
    path = te.save_mlp(tmp_path / "policy.npz", mlp.layers, observation=observation,
                       action=action)
    env = te.parallel_env(short("unicycle_rendezvous", 2.0), observation=observation,
                          action=action, starts="random", terminate_on=())
    expected, _ = rollout(env, mlp.act, 21)
    run = run_document(policy_document(env, path), tmp_path, "--no-recorder", *flags)
    got = np.load(run / "trajectory.npz")
    same_bits(expected, got, ("pose", "control", "phi"))
    if messages:
        assert (run / "messages.log").exists()


def test_a_plug_in_plants_policy_reads_its_own_state_over_the_bus(tmp_path: Path) -> None:
    """Double integrators on the per-host wire: reading.own (vx, vy) crosses the bus in
    the host batch, and the policy's actions are the environment's, bit for bit."""
    from test_learn_env import double_integrators

    observation = te.Observation(neighbors=3, obstacles=0, own=("vx", "vy"))
    action = te.Action()
    mlp = random_mlp(observation.size, seed=4, out=action.size)
    path = te.save_mlp(tmp_path / "policy.npz", mlp.layers, observation=observation,
                       action=action)
    env = te.parallel_env(double_integrators(1.5), observation=observation, action=action,
                          terminate_on=())
    expected, _ = rollout(env, mlp.act, 5)
    run = run_document(policy_document(env, path), tmp_path, "--no-recorder",
                       "--agents-per-process", "3", "--wire", "per-host")
    same_bits(expected, np.load(run / "trajectory.npz"), ("pose", "control", "state"))


@pytest.mark.slow
def test_the_example_trains_and_its_policy_loads(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "learning" / "train.py"), "--generations",
         "2", "--population", "2", "--episodes", "1", "--train-seconds", "2", "--workers", "1",
         "--no-eval", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600,
        cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = (tmp_path / "training.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("generation,")
    policy = te.load_policy(tmp_path / "policy.npz")
    assert policy.meta["observation"]["frame"] == "body"
