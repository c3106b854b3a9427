"""Heading at the goal: the paper's law against `heading_mode: reverse`, measured.

`python docs/tools/heading_study.py [--starts 64] [--seeds 30]` prints the
markdown tables of docs/heading.md: the informed robot alone from many starts
(split by the side of the goal it starts on), then the six-robot group of
scenarios/unicycle_rendezvous.yaml from many random placements.
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import numpy as np
import yaml

from tether_campaign.sweep import sweep
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

ROOT = Path(__file__).resolve().parents[2]
MODES = ("paper", "reverse")
ALONE_DURATION = 400.0


def alone(doc: dict, start: list[float], mode: str) -> tuple[float, float]:  # type: ignore[type-arg]
    """Final distance and heading error of the informed robot with no followers."""
    one = copy.deepcopy(doc)
    one["task"]["heading_mode"] = mode
    # Alone, a robot starting near the y axis far out sits where phi_d is almost flat
    # (~1); it needs longer than the group scenario's 100 s to arrive.
    one["time"]["duration"] = ALONE_DURATION
    one["agents"] = [{"id": one["task"]["informed"][0], "dynamics": "unicycle", "start": start}]
    sim, outcome = run_inprocess(parse_scenario(one))
    return float(np.hypot(*sim.pose[0, :2])), abs(outcome.metrics["final_heading_error"])


def starts(count: int, radius: float, seed: int = 0) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        x, y = rng.uniform(-radius, radius, 2)
        if math.hypot(x, y) < radius:
            out.append([float(x), float(y), float(rng.uniform(-math.pi, math.pi))])
    return out


def _stats(errors: list[float]) -> str:
    e = np.abs(np.array(errors))
    return f"{np.median(e):.3f} | {e.max():.3f} | {np.mean(e < 0.05) * 100:.0f}%"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=30)
    args = parser.parse_args()
    doc = yaml.safe_load((ROOT / "scenarios" / "unicycle_rendezvous.yaml").read_text())

    print(f"Informed robot alone for {ALONE_DURATION:.0f} s, heading errors (rad) by start side:\n")
    print("| mode | side (p - p*) . n_d | starts | final distance max (m) "
          "| median | max | within 0.05 |")
    print("|---|---|---|---|---|---|---|")
    sample = starts(args.starts, 4.5)
    for mode in MODES:
        for side, pick in (("< 0", lambda s: s[0] < 0), ("> 0", lambda s: s[0] > 0)):
            chosen = [s for s in sample if pick(s)]
            results = [alone(doc, s, mode) for s in chosen]
            dist = max(r[0] for r in results)
            print(f"| {mode} | {side} | {len(chosen)} | {dist:.4f} | "
                  + _stats([r[1] for r in results]) + " |")

    print("\nSix robots (scenarios/unicycle_rendezvous.yaml, random placements):\n")
    print("| mode | seeds | converged | connected | heading error median | max "
          "| all robots within 0.05 rad |")
    print("|---|---|---|---|---|---|---|")
    for mode in MODES:
        d = copy.deepcopy(doc)
        d["task"]["heading_mode"] = mode
        rows = list(sweep(d, range(args.seeds)))
        errs = [abs(e) for r in rows for e in r["final_heading_errors"]]
        conv = sum(r["converged"] for r in rows)
        conn = sum(r["connected_throughout"] for r in rows)
        every = sum(r["final_heading_error"] < 0.05 for r in rows)
        print(f"| {mode} | {len(rows)} | {conv}/{len(rows)} | {conn}/{len(rows)} | "
              f"{np.median(errs):.3f} | {max(errs):.3f} | {every}/{len(rows)} |")


if __name__ == "__main__":
    main()
