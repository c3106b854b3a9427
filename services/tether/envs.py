"""Learned controllers (docs/learning.md): a Tether scenario as a PettingZoo environment,
and the files of trained policies that the ``policy`` controller runs in any Tether run.

    import tether.envs

    env = tether.envs.parallel_env("scenarios/unicycle_rendezvous.yaml",
                                   observation=tether.envs.Observation(neighbors=4),
                                   starts="random")
    obs, infos = env.reset(seed=0)
    ...
    tether.envs.save_mlp("policy.npz", layers, observation=env.encoder, action=env.action)

and in a scenario: ``task.controller: {use: policy, params: {path: policy.npz}}``.

The environment needs the ``learn`` extra (pettingzoo, gymnasium; onnxruntime for ONNX
policies): ``bash deploy/install.sh learn``. The rest (observations, actions, the MLP)
needs NumPy only.
"""

from typing import TYPE_CHECKING, Any

from tether_learn.actions import Action
from tether_learn.mlp import MLP, OnnxPolicy, load_mlp, load_policy, n_params, save_mlp, save_onnx
from tether_learn.observation import Observation
from tether_learn.policy import Policy
from tether_learn.rewards import Reward, State

if TYPE_CHECKING:
    from tether_learn.env import TetherParallelEnv, parallel_env


def __getattr__(name: str) -> Any:
    """``parallel_env`` and ``TetherParallelEnv`` import pettingzoo and gymnasium, only
    when they are first used (an ImportError naming the extra when they are missing)."""
    if name in ("parallel_env", "TetherParallelEnv"):
        from tether_learn import env

        return getattr(env, name)
    raise AttributeError(f"module 'tether.envs' has no attribute {name!r}")


__all__ = [
    "MLP",
    "Action",
    "Observation",
    "OnnxPolicy",
    "Policy",
    "Reward",
    "State",
    "TetherParallelEnv",
    "load_mlp",
    "load_policy",
    "n_params",
    "parallel_env",
    "save_mlp",
    "save_onnx",
]
