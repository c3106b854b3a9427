"""Experiment 4: arbitrary initial graphs (the paper's future work).

    nice -n 10 .venv/bin/python experiments/initial_graph.py [--seeds 100]

scenarios/uf_formation.yaml with `task.initial_graph: connected`, its starts dropped
and the seed set (`tether sweep`'s `seeded_variant`): placement gives a connected
initial proximity graph that need not contain the desired graph. The same seeds are
also run with the default (`contains_desired`, the paper's assumption) as the
baseline. Runs are in process, one after another (2 x 100 runs of ~0.25 s).
Writes experiments/results/initial-graph/{runs.json,section.md} and
docs/experiments/initial-graph/initial_graph.png.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from expkit import ROOT, runs, wilson

OUT = ROOT / "experiments" / "results" / "initial-graph"
FIG = ROOT / "docs" / "experiments" / "initial-graph"
COMMAND = "nice -n 10 .venv/bin/python experiments/initial_graph.py --seeds {n}"
MODES = ("connected", "contains_desired")


def run(doc: dict[str, Any], seed: int, mode: str) -> dict[str, Any]:
    from tether_orchestrator.inprocess import run_inprocess
    from tether_orchestrator.sweep import seeded_variant, succeeded
    from tether_schemas.loading import parse_scenario

    d = copy.deepcopy(doc)
    d["task"]["initial_graph"] = mode
    s = parse_scenario(seeded_variant(d, seed))
    xy = s.starts_array()[:, :2]
    index = {a.id: i for i, a in enumerate(s.agents)}
    rc = s.world.sensing_radius
    missing = sum(float(np.linalg.norm(xy[index[a]] - xy[index[b]])) >= rc
                  for a, b in getattr(s.task, "edges", []))
    sim, outcome = run_inprocess(s)
    m = outcome.metrics
    end = sim.pose[:, :2]
    missing_end = sum(float(np.linalg.norm(end[index[a]] - end[index[b]])) >= rc
                      for a, b in getattr(s.task, "edges", []))
    speed = float(np.abs(sim.controls[-1]).max()) if sim.controls else 0.0
    contact = [k for k in ("min_pair_distance", "min_obstacle_distance", "min_boundary_distance")
               if m[k] is not None and m[k] <= 0.0]
    return {"seed": seed, "mode": mode, "missing_at_start": int(missing),
            "missing_at_end": int(missing_end), "final_speed": speed,
            "success": succeeded(m), "connected_throughout": bool(m["connected_throughout"]),
            "converged": bool(m.get("converged")), "contact": contact,
            "final_error": m.get("final_error"), "convergence_time": m.get("convergence_time"),
            "fiedler_min": m["fiedler_min"], "min_pair_distance": m["min_pair_distance"],
            "min_obstacle_distance": m["min_obstacle_distance"]}


def outcome(r: dict[str, Any]) -> str:
    """How a run ended: success, or every rule it broke."""
    if r["success"]:
        return "success"
    why = []
    if not r["connected_throughout"]:
        why.append("graph disconnected")
    if r["contact"]:
        why.append("contact")
    if not r["converged"]:
        why.append("not converged")
    return " + ".join(why) or "other"


def report(rows: list[dict[str, Any]]) -> str:
    lines = ["| initial graph | runs | success | 95 % interval | median convergence (s) | "
             "desired edges out of range at the start (of 28): median [min, max] |",
             "|---|---|---|---|---|---|"]
    for mode in MODES:
        mine = [r for r in rows if r["mode"] == mode]
        n, k = len(mine), sum(r["success"] for r in mine)
        lo, hi = wilson(k, n)
        t = [r["convergence_time"] for r in mine if r["success"]]
        miss = [r["missing_at_start"] for r in mine]
        med = f"{np.median(t):.1f}" if t else "–"
        lines.append(f"| `{mode}` | {n} | {k}/{n} ({100 * k / n:.0f} %) | [{lo:.2f}, {hi:.2f}] "
                     f"| {med} | {np.median(miss):.0f} [{min(miss)}, {max(miss)}] |")
    lines += ["", "How the runs end (every rule a failed run broke):", "",
              "| initial graph | outcome | runs | final error: median [min, max] | "
              "desired edges out of range at the end: median [min, max] | largest final "
              "speed (m/s): median |", "|---|---|---|---|---|---|"]
    for mode in MODES:
        mine = [r for r in rows if r["mode"] == mode]
        kinds: dict[str, list[dict[str, Any]]] = {}
        for r in mine:
            kinds.setdefault(outcome(r), []).append(r)
        for kind, rs in sorted(kinds.items(), key=lambda kv: -len(kv[1])):
            e = [r["final_error"] for r in rs]
            me = [r["missing_at_end"] for r in rs]
            v = [r["final_speed"] for r in rs]
            lines.append(f"| `{mode}` | {kind} | {len(rs)} | {np.median(e):.3g} "
                         f"[{min(e):.3g}, {max(e):.3g}] | {np.median(me):.0f} [{min(me)}, "
                         f"{max(me)}] | {np.median(v):.2g} |")
    conn = [r for r in rows if r["mode"] == "connected"]
    lines += ["", "`connected`: success against the number of desired edges out of range at "
              "the start:", "", "| desired edges out of range | runs | success |", "|---|---|---|"]
    bins = [(0, 4), (5, 8), (9, 12), (13, 28)]
    for a, b in bins:
        rs = [r for r in conn if a <= r["missing_at_start"] <= b]
        if rs:
            k = sum(r["success"] for r in rs)
            lines.append(f"| {a}–{b} | {len(rs)} | {k}/{len(rs)} ({100 * k / len(rs):.0f} %) |")
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conn = [r for r in rows if r["mode"] == "connected"]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for ok, colour, label in ((True, "tab:green", "connected: success"),
                              (False, "tab:red", "connected: failure")):
        rs = [r for r in conn if r["success"] == ok]
        ax.semilogy([r["missing_at_start"] for r in rs],
                    [max(r["final_error"], 1e-12) for r in rs], "o", color=colour, alpha=0.6,
                    label=label)
    base = [r for r in rows if r["mode"] == "contains_desired"]
    ax.semilogy([r["missing_at_start"] for r in base], [max(r["final_error"], 1e-12) for r in base],
                "x", color="tab:blue", alpha=0.6, label="contains_desired (baseline)")
    ax.axhline(1e-3, color="grey", lw=0.8, ls="--", label="tolerance")
    ax.set_xlabel("desired edges out of sensing range at the start")
    ax.set_ylabel("final formation error")
    ax.set_title("uf_formation: final error against the initial graph")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def measure(seeds: int) -> list[dict[str, Any]]:
    doc = yaml.safe_load((ROOT / "scenarios" / "uf_formation.yaml").read_text())
    rows = []
    for mode in MODES:
        for seed in range(seeds):
            rows.append(run(doc, seed, mode))
            print(mode, seed, outcome(rows[-1]), flush=True)
    return rows


def main() -> int:
    rows = runs(OUT, __doc__ or "", measure)
    figure(rows, FIG / "initial_graph.png")
    n = len({r["seed"] for r in rows})
    section = (f"```sh\n{COMMAND.format(n=n)}\n```\n\n{report(rows)}\n\n"
               "![initial_graph](experiments/initial-graph/initial_graph.png)\n")
    (OUT / "section.md").write_text(section)
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
