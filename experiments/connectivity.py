"""Experiment 5: the team estimates its own algebraic connectivity over neighbour messages.

    nice -n 10 .venv/bin/python experiments/connectivity.py

Every agent runs the example package's ``lambda2-formation`` (the paper's formation law,
and Yang et al.'s power iteration with PI average consensus over neighbour messages,
examples/controllers/tether_examples/connectivity.py), whose ``phi`` is its estimate of
lambda_2; the world measures the true lambda_2 of the proximity graph every tick
(metrics.npz's ``fiedler``). Runs in process (the distributed runs give the same bits:
tests/test_user_controllers.py), on uf_formation (50 s as in the paper, and 100 s) and
a 7 x 7 grid formation (bench/scenarios.py, 100 s), each with no message loss and with
10 % of the links lost (``drop_messages``, channel neighbour, every agent, the whole
run). Then the flooding example (``flood``: the informed agent's goal, one hop a tick) on a chain
and on the grid's start. Writes experiments/results/connectivity/{runs.json,section.md}
and docs/experiments/connectivity/connectivity.png.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from expkit import ROOT

sys.path.insert(0, str(ROOT))
OUT = ROOT / "experiments" / "results" / "connectivity"
FIG = ROOT / "docs" / "experiments" / "connectivity"
COMMAND = "nice -n 10 .venv/bin/python experiments/connectivity.py"
LOSS = 0.1


def scenarios() -> dict[str, dict[str, Any]]:
    import yaml
    from bench.scenarios import formation

    uf = yaml.safe_load((ROOT / "scenarios" / "uf_formation.yaml").read_text())
    long = copy.deepcopy(uf)
    long["time"]["duration"] = 100.0
    return {"uf_formation, 50 s": uf, "uf_formation, 100 s": long,
            "7 x 7 grid formation, 100 s": formation(49, duration=100.0)}


def run(doc: dict[str, Any], loss: float) -> dict[str, Any]:
    from tether_orchestrator.inprocess import run_inprocess
    from tether_schemas.loading import parse_scenario

    doc = copy.deepcopy(doc)
    doc["task"]["controller"] = {"use": "lambda2-formation"}
    if loss:
        doc["faults"] = [{"kind": "drop_messages", "channel": "neighbour", "probability": loss,
                          "from": 0.0, "to": doc["time"]["duration"]}]
    sim, outcome = run_inprocess(parse_scenario(doc))
    estimate = sim.trajectory()["phi"]  # (T-1, N): each agent's, with its command of tick k
    truth = sim.series.arrays()["fiedler"][:-1]  # of state k, the one its reading came from
    half = slice(len(truth) // 2, len(truth))
    rel = np.abs(estimate[half] - truth[half, None]) / truth[half, None]
    return {"t": (np.arange(len(truth)) * doc["time"]["dt"]).tolist(),
            "truth": truth.tolist(), "mean": estimate.mean(axis=1).tolist(),
            "low": estimate.min(axis=1).tolist(), "high": estimate.max(axis=1).tolist(),
            "error_mean": float(rel.mean()), "error_max": float(rel.max()),
            "final_truth": float(truth[-1]), "final_mean": float(estimate[-1].mean()),
            "formation_error": outcome.metrics["final_error"],
            "messages": outcome.metrics["messages"], "agents": sim.n}


def figure(results: dict[str, dict[str, Any]]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(k.rsplit(" | ", 1)[0] for k in results))
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        for loss, color in ((0.0, "tab:blue"), (LOSS, "tab:orange")):
            r = results[f"{name} | {loss:g}"]
            ax.fill_between(r["t"], r["low"], r["high"], color=color, alpha=0.2, lw=0)
            ax.plot(r["t"], r["mean"], color=color,
                    label=f"agents' estimates, {loss:.0%} loss (mean, min-max)")
        ax.plot(r["t"], r["truth"], "k--", lw=1.2, label="true lambda_2 (the world's)")
        ax.set_ylim(0, 1.15 * max(max(r["high"]), max(r["truth"])))
        ax.set_title(name)
        ax.set_xlabel("t (s)")
    axes[0][0].set_ylabel("lambda_2")
    axes[0][0].legend(fontsize=7, loc="upper right")
    FIG.mkdir(parents=True, exist_ok=True)
    path = FIG / "connectivity.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def section(results: dict[str, dict[str, Any]]) -> str:
    from tether_examples.connectivity import Lambda2Formation

    gains = Lambda2Formation.Params().model_dump()
    lines = [
        f"Made by `{COMMAND}` (in process; {len(results)} runs).",
        "",
        "Gains (the controller's defaults): " + ", ".join(f"{k} = {v:g}"
                                                          for k, v in gains.items()) + ".",
        "",
        "| scenario | message loss | agents | true lambda_2 at the end | agents' mean estimate "
        "at the end | mean relative error, last half | largest, last half | formation "
        "error at the end | messages lost |",
        "|---|---|---|---|---|---|---|---|---|"]
    for key, r in results.items():
        name, loss = key.rsplit(" | ", 1)
        lost = r["messages"]["dropped"].get("lost", 0)
        lines.append(f"| {name} | {float(loss):.0%} | {r['agents']} | {r['final_truth']:.4f} "
                     f"| {r['final_mean']:.4f} | {r['error_mean']:.2%} | {r['error_max']:.1%} "
                     f"| {r['formation_error']:.2g} | {lost} of "
                     f"{r['messages']['delivered'] + lost} |")
    lines += ["", "![each agent's lambda_2 estimate against the true lambda_2]"
              "(experiments/connectivity/connectivity.png)"]
    return "\n".join(lines) + "\n"


def hops_from(xy: np.ndarray, radius: float, source: int) -> list[int]:
    """Each agent's distance in hops from ``source`` in the proximity graph (BFS)."""
    from expkit import adjacency

    a = adjacency(xy, radius)
    far = [-1] * len(xy)
    far[source] = 0
    frontier = [source]
    while frontier:
        reached = sorted({j for i in frontier for j in np.flatnonzero(a[i]).tolist()
                          if far[j] < 0})
        for j in reached:
            far[j] = far[frontier[0]] + 1
        frontier = reached
    return far


FLOODING = """
**Flooding** (`flood`, examples/controllers/tether_examples/flooding.py): the informed
agent knows a goal; every agent that knows it broadcasts it with its hop count, and one
that hears it takes the smallest count plus one. A message of tick k arrives with the
readings of state k+1, so an agent h hops away knows the goal at tick h, and the whole
team at the informed agent's eccentricity (nobody moves, so the graph is the start's;
tests/test_user_controllers.py checks it on random placements too):

"""


def flooding() -> list[str]:
    """The flooding example: when each agent first knew the goal, against its hops."""
    import yaml
    from bench.scenarios import formation

    from tether_orchestrator.inprocess import run_inprocess
    from tether_schemas.loading import parse_scenario

    chain = yaml.safe_load((ROOT / "scenarios" / "flood_chain.yaml").read_text())
    grid = formation(49, duration=2.0)
    grid["task"] = {"kind": "free", "informed": ["a0"],
                    "controller": {"use": "flood", "params": {"goal": [0.0, 0.0]}}}
    lines = ["| team | agents | the informed agent's eccentricity (hops) | last agent to know "
             "the goal, at tick | every agent at tick = its hops from the informed one |",
             "|---|---|---|---|---|"]
    for name, doc in (("scenarios/flood_chain.yaml (a chain)", chain),
                      ("7 x 7 grid formation's start, a0 (a corner) informed", grid)):
        s = parse_scenario(doc)
        sim, _ = run_inprocess(s)
        known = sim.trajectory()["phi"][-1].astype(int).tolist()
        informed = s.agent_ids.index(s.task.informed[0])  # type: ignore[union-attr]
        hops = hops_from(s.starts_array()[:, :2], s.world.sensing_radius, informed)
        lines.append(f"| {name} | {len(known)} | {max(hops)} | {max(known)} | "
                     f"{'yes' if known == hops else 'no'} |")
    return lines


def main() -> int:
    results = {f"{name} | {loss:g}": run(doc, loss)
               for name, doc in scenarios().items() for loss in (0.0, LOSS)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "runs.json").write_text(json.dumps(
        {k: {x: v for x, v in r.items() if x not in ("t", "truth", "mean", "low", "high")}
         for k, r in results.items()}, indent=1))
    figure(results)
    (OUT / "section.md").write_text(section(results) + FLOODING + "\n".join(flooding()) + "\n")
    print(f"wrote {OUT / 'section.md'} and {FIG / 'connectivity.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
