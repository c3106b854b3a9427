"""Regenerate the start of uf_formation.yaml: `python scenarios/make_uf_start.py [SEED]`.

The start is the desired shape rotated at random, shrunk to 0.8 of its size,
with N(0, 0.25 m) noise on every agent, shifted to (-3, -2); it is redrawn
until every desired edge is shorter than R_c - delta_2 (so the initial graph
contains the desired graph with b_ij = 1) and every pair is farther apart than
delta_1. Prints the `agents:` block to paste into the scenario.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent


def make_start(doc: dict, seed: int) -> dict[str, np.ndarray]:  # type: ignore[type-arg]
    shape = {k: np.array(v, dtype=float) for k, v in doc["task"]["shape"].items()}
    ids = list(shape)
    points = np.array([shape[i] for i in ids])
    centred = points - points.mean(axis=0)
    limit = doc["world"]["sensing_radius"] - doc["task"]["connectivity_buffer"]
    delta1 = doc["task"]["collision_buffer"]
    rng = np.random.default_rng(seed)
    while True:
        a = rng.uniform(-np.pi, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        start = centred @ rot.T * 0.8 + rng.normal(0, 0.25, size=centred.shape) + (-3.0, -2.0)
        at = dict(zip(ids, start, strict=True))
        edges_ok = all(np.linalg.norm(at[i] - at[j]) < limit for i, j in doc["task"]["edges"])
        gaps = np.linalg.norm(start[:, None] - start[None], axis=2) + np.eye(len(ids)) * 1e9
        if edges_ok and gaps.min() > delta1:
            return at


def main() -> None:
    seed = int(sys.argv[1]) if len(sys.argv) > 1 else 0
    doc = yaml.safe_load((HERE / "uf_formation.yaml").read_text())
    print("agents:")
    for i, (x, y) in make_start(doc, seed).items():
        print(f"  - {{id: {i}, dynamics: single_integrator, start: [{x:.4f}, {y:.4f}]}}")


if __name__ == "__main__":
    main()
