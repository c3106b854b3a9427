"""Shared pieces of the learning tests: short scenarios, random MLPs, env rollouts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

import tether.envs as te
from scenkit import ROOT, paper

FREE = ROOT / "scenarios" / "ji_egerstedt.yaml"
OBS = te.Observation(neighbors=3, obstacles=2, frame="body")
ACT = te.Action(max_speed=1.0, max_turn_rate=2.0)


def short(name: str, seconds: float) -> dict[str, Any]:
    """A paper scenario (or "free": scenarios/ji_egerstedt.yaml) of ``seconds``."""
    if name == "free":
        import yaml

        doc: dict[str, Any] = yaml.safe_load(FREE.read_text())
        doc["time"]["duration"] = seconds
        return doc
    return paper(name, seconds)


def random_mlp(in_size: int, seed: int = 0, hidden: int = 12, out: int = 2,
               scale: float = 0.6) -> te.MLP:
    sizes = [in_size, hidden, out]
    theta = np.random.default_rng(seed).normal(0.0, scale, te.n_params(sizes))
    return te.MLP.from_flat(theta, sizes)


def rollout(env: Any, act: Any, seed: int) -> tuple[dict[str, np.ndarray], list[Any]]:
    """An episode of ``env`` with every agent on ``act`` (rows in, rows out): its
    trajectory and the observations of every step."""
    obs, _ = env.reset(seed=seed)
    ids = env.possible_agents
    seen = []
    while env.agents:
        x = np.stack([obs[a] for a in ids])
        seen.append(x)
        obs, *_ = env.step(dict(zip(ids, act(x), strict=True)))
    return env.trajectory(), seen


def policy_document(env: Any, path: Path, **params: Any) -> dict[str, Any]:
    """The episode's scenario with every agent on the policy controller of ``path``."""
    return env.scenario_document({"use": "policy", "params": {"path": str(path), **params}})


def write_json(doc: dict[str, Any], path: Path) -> Path:
    path.write_text(json.dumps(doc))
    return path


def same_bits(a: dict[str, np.ndarray], b: Any, keys: tuple[str, ...] = ("pose", "control")
              ) -> None:
    for key in keys:
        assert a[key].shape == b[key].shape, key
        assert a[key].tobytes() == b[key].tobytes(), \
            f"{key} differs by up to {np.abs(a[key] - b[key]).max()}"
