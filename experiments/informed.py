"""Experiment 3: which robot to inform (the paper's future work).

    nice -n 10 .venv/bin/python experiments/informed.py [--seeds 100]

Per placement seed: scenarios/unicycle_rendezvous.yaml with its starts dropped and
the seed set (`tether sweep`'s `seeded_variant`) is resolved once; those starts are
then kept and every robot in turn is made the informed one (one run each), so each
rule (highest degree, closeness, eigenvector centrality of the initial proximity
graph; a seeded random robot) is one of these runs and the best robot of each
placement is known. Runs are in process, one after another (600 runs of ~0.25 s).
Writes experiments/results/informed/{runs.json,section.md} and
docs/experiments/informed/informed.png.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.stats import spearmanr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from expkit import ROOT, adjacency, argmax_lowest, centralities, runs, wilson, with_starts

RULES = ("degree", "closeness", "eigenvector", "random")
NEAREST = "nearest the goal (not a graph rule)"
OUT = ROOT / "experiments" / "results" / "informed"
FIG = ROOT / "docs" / "experiments" / "informed"
COMMAND = "nice -n 10 .venv/bin/python experiments/informed.py --seeds {n}"


def placement(doc: dict[str, Any], seed: int) -> dict[str, Any]:
    """The seed's resolved starts, the initial graph's centralities and each rule's pick."""
    from tether_orchestrator.sweep import seeded_variant
    from tether_schemas.loading import parse_scenario

    s = parse_scenario(seeded_variant(doc, seed))
    starts = [list(a.start or ()) for a in s.agents]
    xy = s.starts_array()[:, :2]
    cent = centralities(adjacency(xy, s.world.sensing_radius))
    pick = {rule: argmax_lowest(cent[rule]) for rule in ("degree", "closeness", "eigenvector")}
    pick["random"] = int(np.random.default_rng([seed, 3]).integers(len(starts)))
    goal = np.array(getattr(s.task, "goal", (0.0, 0.0)))
    return {"seed": seed, "starts": starts, "pick": pick,
            "centrality": {k: v.tolist() for k, v in cent.items()},
            "goal_distance": np.linalg.norm(xy - goal, axis=1).tolist()}


def run_informed(doc: dict[str, Any], starts: list[list[float]], robot: int) -> dict[str, Any]:
    """One run with these starts and `task.informed: [robot]`; Assumption 1 refusals are rows."""
    from tether_core.errors import ScenarioError
    from tether_orchestrator.inprocess import run_inprocess
    from tether_orchestrator.sweep import succeeded
    from tether_schemas.loading import parse_scenario

    d = with_starts(doc, starts)
    d["task"]["informed"] = [d["agents"][robot]["id"]]
    try:
        s = parse_scenario(d)
    except ScenarioError as e:
        return {"robot": robot, "refused": "; ".join(str(p) for p in e.problems)}
    _, outcome = run_inprocess(s)
    m = outcome.metrics
    return {"robot": robot, "refused": "", "success": succeeded(m),
            "converged": bool(m.get("converged")), "convergence_time": m.get("convergence_time"),
            "connected_throughout": bool(m["connected_throughout"]),
            "final_error": m.get("final_error"),
            "final_heading_error": m.get("final_heading_error")}


def measure(seeds: int) -> list[dict[str, Any]]:
    doc = yaml.safe_load((ROOT / "scenarios" / "unicycle_rendezvous.yaml").read_text())
    rows = []
    for seed in range(seeds):
        p = placement(doc, seed)
        p["runs"] = [run_informed(doc, p["starts"], r) for r in range(len(p["starts"]))]
        rows.append(p)
        print(f"seed {seed}: " + " ".join(
            f"{r['convergence_time'] if r.get('success') else 'x'}" for r in p["runs"]),
            flush=True)
    return rows


def _time(run: dict[str, Any], worst: float) -> float:
    """Convergence time of a successful run, else `worst` (ranks a failure last)."""
    return float(run["convergence_time"]) if run.get("success") else worst


def report(rows: list[dict[str, Any]], duration: float) -> tuple[str, dict[str, Any]]:
    n = len(rows)
    refused = sum(bool(r["refused"]) for p in rows for r in p["runs"])
    worst = duration + 1.0
    lines = [f"{n} placements (seeds 0..{n - 1}), 6 robots each: {6 * n} runs, "
             f"{refused} refused by the Assumption 1 check.", "",
             "| rule | success | 95 % interval | median convergence (s) | quartiles (s) | "
             "best robot of the placement | mean excess over the best (s) |",
             "|---|---|---|---|---|---|---|"]
    best = [min(_time(r, worst) for r in p["runs"]) for p in rows]
    stats: dict[str, Any] = {}
    for rule in (*RULES, NEAREST, "best (oracle)"):
        if rule == "best (oracle)":
            chosen = [min(p["runs"], key=lambda r: _time(r, worst)) for p in rows]
        elif rule == NEAREST:
            chosen = [p["runs"][int(np.argmin(p["goal_distance"]))] for p in rows]
        else:
            chosen = [p["runs"][p["pick"][rule]] for p in rows]
        k = sum(bool(r.get("success")) for r in chosen)
        lo, hi = wilson(k, n)
        times = np.array([r["convergence_time"] for r in chosen if r.get("success")])
        is_best = sum(_time(r, worst) <= b + 1e-9 for r, b in zip(chosen, best, strict=True))
        excess = np.mean([_time(r, worst) - b for r, b in zip(chosen, best, strict=True)])
        q = np.percentile(times, [25, 50, 75]) if len(times) else [np.nan] * 3
        stats["nearest goal" if rule == NEAREST else rule] = times
        lines.append(f"| {rule} | {k}/{n} ({100 * k / n:.0f} %) | [{lo:.2f}, {hi:.2f}] | "
                     f"{q[1]:.1f} | {q[0]:.1f} – {q[2]:.1f} | {is_best}/{n} | {excess:.1f} |")
    # Rank correlation, per placement, of a robot's score with its convergence time.
    lines += ["", "Spearman rank correlation, within each placement (6 robots), of a robot's "
              "score with the convergence time when it is the informed one (failures rank last; "
              "negative: a higher score converges sooner):", "",
              "| score | median rho | mean rho | placements with rho < 0 | placements "
              "(score not constant) |", "|---|---|---|---|---|"]
    for score in ("degree", "closeness", "eigenvector", "goal_distance"):
        rhos = []
        for p in rows:
            v = np.array(p["goal_distance"] if score == "goal_distance" else p["centrality"][score])
            t = np.array([_time(r, worst) for r in p["runs"]])
            if np.ptp(v) < 1e-12 or np.ptp(t) < 1e-12:
                continue
            rhos.append(float(spearmanr(v, t)[0]))
        r_ = np.array(rhos)
        name = "distance to the goal (not a graph score)" if score == "goal_distance" else score
        lines.append(f"| {name} | {np.median(r_):.2f} | {r_.mean():.2f} | "
                     f"{int((r_ < 0).sum())} | {len(r_)} |")
    agree = sum(p["pick"]["degree"] == p["pick"]["closeness"] == p["pick"]["eigenvector"]
                for p in rows)
    r0 = sum(p["pick"]["degree"] == 0 for p in rows)
    complete = sum(np.ptp(p["centrality"]["degree"]) < 1e-12 for p in rows)
    failed = [(p["seed"], r["robot"]) for p in rows for r in p["runs"] if not r.get("success")]
    lines += ["", f"The three centralities pick the same robot in {agree}/{n} placements; "
              f"highest degree is robot 0 in {r0}/{n} (the initial graph is complete in "
              f"{complete}, where every rule's tie goes to robot 0). Runs that did not succeed: "
              f"{len(failed)}/{6 * n} ((seed, informed robot): {failed})."]
    return "\n".join(lines), stats


def figure(rows: list[dict[str, Any]], stats: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c_ax) = plt.subplots(1, 3, figsize=(15, 4.2))
    names = list(stats)
    a.boxplot([stats[k] for k in names])
    a.set_xticks(range(1, len(names) + 1), names)
    a.set_ylabel("convergence time (s), successful runs")
    a.set_title("informed robot chosen by rule")
    a.tick_params(axis="x", rotation=20)
    for p in rows:
        c = np.array(p["centrality"]["closeness"])
        t = np.array([r["convergence_time"] if r.get("success") else np.nan for r in p["runs"]])
        b.plot(c, t, ".", color="tab:blue", alpha=0.35)
        c_ax.plot(p["goal_distance"], t, ".", color="tab:orange", alpha=0.35)
    b.set_xlabel("closeness centrality of the informed robot")
    b.set_ylabel("convergence time (s)")
    b.set_title("every robot of every placement")
    c_ax.set_xlabel("informed robot's initial distance to the goal (m)")
    c_ax.set_ylabel("convergence time (s)")
    c_ax.set_title("every robot of every placement")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    rows = runs(OUT, __doc__ or "", measure)
    doc = yaml.safe_load((ROOT / "scenarios" / "unicycle_rendezvous.yaml").read_text())
    text, stats = report(rows, float(doc["time"]["duration"]))
    figure(rows, stats, FIG / "informed.png")
    section = (f"```sh\n{COMMAND.format(n=len(rows))}\n```\n\n{text}\n\n"
               "![informed](experiments/informed/informed.png)\n")
    (OUT / "section.md").write_text(section)
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
