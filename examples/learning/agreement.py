"""How closely an ONNX export of a policy agrees with its NumPy MLP (docs/learning.md):
per observation, and in closed loop over whole episodes of the paper's rendezvous.

    python examples/learning/agreement.py examples/learning/result/policy.npz

Exports the MLP with tether.envs.save_onnx as float64 and float32 (needs the onnx
package), runs each through onnxruntime (CPU, one thread) and prints the largest
difference of the actions on 10,000 observations met in episodes, and of the positions
and headings (wrapped) over five 100-s episodes with every robot on the ONNX model
against the NumPy one.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

import tether.envs

ROOT = Path(__file__).resolve().parents[2]


def rollout(env: tether.envs.TetherParallelEnv, act: object, seed: int
            ) -> tuple[np.ndarray, list[np.ndarray]]:
    obs, _ = env.reset(seed=seed)
    ids = env.possible_agents
    seen = []
    while env.agents:
        x = np.stack([obs[a] for a in ids])
        seen.append(x)
        obs, *_ = env.step(dict(zip(ids, act(x), strict=True)))  # type: ignore[operator]
    return env.trajectory()["pose"], seen


def main(path: str) -> int:
    mlp = tether.envs.load_mlp(path)
    observation = tether.envs.Observation.model_validate(mlp.meta["observation"])
    action = tether.envs.Action.model_validate(mlp.meta["action"])
    doc = yaml.safe_load((ROOT / "scenarios" / "unicycle_rendezvous.yaml").read_text())
    env = tether.envs.parallel_env(doc, observation=observation, action=action,
                                   starts="random", terminate_on=())
    reference = [rollout(env, mlp.act, seed) for seed in range(2000, 2005)]
    x = np.concatenate([np.concatenate(seen) for _, seen in reference])[:10_000]
    with tempfile.TemporaryDirectory() as tmp:
        for dtype in (np.float64, np.float32):
            onnx = tether.envs.load_policy(tether.envs.save_onnx(
                Path(tmp) / f"p-{dtype.__name__}.onnx", mlp.layers, dtype=dtype))
            rows = np.abs(onnx.act(x) - mlp.act(x)).max()
            got = [rollout(env, onnx.act, seed)[0] for seed in range(2000, 2005)]
            where = max(np.abs(g[..., :2] - p[..., :2]).max()
                        for g, (p, _) in zip(got, reference, strict=True))
            turn = max(np.abs(np.angle(np.exp(1j * (g[..., 2] - p[..., 2])))).max()
                       for g, (p, _) in zip(got, reference, strict=True))
            print(f"ONNX {dtype.__name__}: actions differ by at most {rows:.2g} on "
                  f"{len(x)} observations; over 5 episodes of {env.sim.ticks} ticks, "
                  f"positions by at most {where:.2g} m and headings by {turn:.2g} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else
                          str(ROOT / "examples" / "learning" / "result" / "policy.npz")))
