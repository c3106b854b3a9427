"""summary.md and figures/ from results.parquet (``tether campaign report DIR``).

Per cell: runs, successes, the success rate with its 95 % Wilson score interval,
the median convergence time of the runs that converged, the worst (smallest)
Fiedler value any run reached, and how many runs failed to run. Figures: the
success rate over the first two grid axes as a heat map (over one axis: a line
with the Wilson interval), and per cell the distributions of the convergence
time and of the minimum Fiedler value. Each figure is drawn on its own: one
that fails is a line in ``Report.failed`` (the campaign's command prints it and
exits 1), and never costs the table, the summary or the other figures.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial proportion (0, 1 when n = 0): scipy's,
    which gives 0 and 1 exactly at 0 and n successes (a hand-written formula gave 2.8e-17
    for 0 of 6, and the success-rate figure's error bar came out negative)."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def per_cell(rows: list[dict[str, Any]], manifest: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for index, values in enumerate(manifest["cells"]):
        mine = [r for r in rows if r["cell"] == index]
        ran = [r for r in mine if r["status"] not in ("error", "lost")]
        wins = sum(bool(r["success"]) for r in mine)
        times = [r["convergence_time"] for r in ran if r.get("convergence_time") is not None]
        fiedler = [r["fiedler_min"] for r in ran if r.get("fiedler_min") is not None]
        low, high = wilson(wins, len(mine))
        out.append({
            "cell": index, "values": values, "runs": len(mine), "successes": wins,
            "rate": wins / len(mine) if mine else float("nan"), "low": low, "high": high,
            "median_convergence_time": statistics.median(times) if times else None,
            "worst_fiedler_min": min(fiedler) if fiedler else None,
            "failed_to_run": len(mine) - len(ran),
            "convergence_times": times, "fiedler_mins": fiedler,
        })
    return out


def _fmt(x: float | None, spec: str = ".3g") -> str:
    return "–" if x is None else format(x, spec)


def summary_markdown(stats: list[dict[str, Any]], manifest: dict[str, Any]) -> str:
    paths = list(manifest["grid"])
    seeds = manifest["seeds"]
    lines = [
        f"# Campaign {manifest['name']}",
        "",
        f"Scenario `{manifest['scenario']}`, mode {manifest['mode']}, seeds "
        f"{seeds['first']}..{seeds['first'] + seeds['count'] - 1} per cell, "
        f"{len(stats)} cells, {sum(s['runs'] for s in stats)} runs in the table.",
        "",
        "Success: connected throughout, no contact, converged (`tether sweep`'s rule). "
        "Interval: 95 % Wilson score. Median convergence time over the runs that converged; "
        "worst Fiedler minimum over every run.",
        "",
        "| cell | " + " | ".join(f"`{p}`" for p in paths) + (" | " if paths else "")
        + "runs | success | 95 % interval | median convergence (s) | worst Fiedler min "
        "| failed to run |",
        "|---|" + "---|" * len(paths) + "---|---|---|---|---|---|",
    ]
    for s in stats:
        vals = " | ".join(json.dumps(s["values"][p]) for p in paths)
        lines.append(
            f"| {s['cell']} | " + (vals + " | " if paths else "")
            + f"{s['runs']} | {s['successes']}/{s['runs']} ({_fmt(100 * s['rate'], '.0f')} %) "
            f"| [{s['low']:.2f}, {s['high']:.2f}] | {_fmt(s['median_convergence_time'])} "
            f"| {_fmt(s['worst_fiedler_min'], '.3g')} | {s['failed_to_run']} |")
    return "\n".join(lines) + "\n"


@dataclass
class Report:
    """What ``write_report`` made: the files written, and one line per figure that could not
    be drawn (naming it and why; the summary and the other figures are written)."""

    written: list[Path] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def write_report(path: Path, rows: list[dict[str, Any]], manifest: dict[str, Any],
                 figures: bool = True) -> Report:
    """DIR/summary.md and DIR/figures/*.png."""
    stats = per_cell(rows, manifest)
    report = Report(written=[path / "summary.md"])
    (path / "summary.md").write_text(summary_markdown(stats, manifest), encoding="utf-8")
    if figures:
        _figures(path / "figures", stats, manifest, report)
    return report


Stats = list[dict[str, Any]]
Drawer = Callable[[Stats, dict[str, Any]], Any]  # a matplotlib Figure


def _figures(out: Path, stats: Stats, manifest: dict[str, Any], report: Report) -> None:
    """Each figure on its own: one that fails to draw is a line in ``report.failed``, and
    the others are still drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    for name, draw in _plan(stats, manifest):
        try:
            fig = draw(stats, manifest)
            fig.tight_layout()
            fig.savefig(out / name, dpi=110)
        except Exception as e:  # a figure is not worth the table: say which and go on
            why = " ".join(f"{type(e).__name__}: {e}".split())
            report.failed.append(f"could not draw {out / name}: {why}")
        else:
            report.written.append(out / name)
        finally:
            plt.close("all")


def _plan(stats: Stats, manifest: dict[str, Any]) -> list[tuple[str, Drawer]]:
    """(file name, drawer) of every figure this campaign has."""
    paths = list(manifest["grid"])
    plan: list[tuple[str, Drawer]] = []
    if len(paths) >= 2:
        plan.append(("success_heatmap.png", _heatmap))
    elif len(paths) == 1:
        plan.append(("success_rate.png", _rate_line))
    for key, name, unit in (("convergence_times", "convergence_time", "s"),
                            ("fiedler_mins", "fiedler_min", "")):
        if any(s[key] for s in stats):
            plan.append((f"{name}.png", partial(_distribution, key, name, unit)))
    return plan


def _heatmap(stats: Stats, manifest: dict[str, Any]) -> Any:
    """The success rate over the first two grid axes (the other axes pooled)."""
    import matplotlib.pyplot as plt
    import numpy as np

    paths = list(manifest["grid"])
    px, py = paths[0], paths[1]
    xs, ys = manifest["grid"][px], manifest["grid"][py]
    wins = np.zeros((len(ys), len(xs)))
    runs = np.zeros((len(ys), len(xs)))
    for s in stats:
        i, j = ys.index(s["values"][py]), xs.index(s["values"][px])
        wins[i, j] += s["successes"]
        runs[i, j] += s["runs"]
    with np.errstate(invalid="ignore"):
        rate = wins / runs
    fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(xs), 1.0 + 0.6 * len(ys)))
    im = ax.imshow(rate, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(xs)), [json.dumps(x) for x in xs])
    ax.set_yticks(range(len(ys)), [json.dumps(y) for y in ys])
    ax.set_xlabel(px)
    ax.set_ylabel(py)
    for i in range(len(ys)):
        for j in range(len(xs)):
            if runs[i, j]:
                ax.text(j, i, f"{100 * rate[i, j]:.0f}", ha="center", va="center",
                        color="w" if rate[i, j] < 0.6 else "k", fontsize=8)
    fig.colorbar(im, ax=ax, label="success rate")
    pooled = f" (pooled over {', '.join(paths[2:])})" if len(paths) > 2 else ""
    ax.set_title(f"{manifest['name']}: success rate{pooled}", fontsize=9)
    return fig


def _rate_line(stats: Stats, manifest: dict[str, Any]) -> Any:
    """The success rate over the one grid axis, with its Wilson interval."""
    import matplotlib.pyplot as plt
    import numpy as np

    (p,) = manifest["grid"]
    fig, ax = plt.subplots(figsize=(5, 3))
    x = np.arange(len(stats))
    rate = np.array([s["rate"] for s in stats])
    err = np.array([[s["rate"] - s["low"] for s in stats],
                    [s["high"] - s["rate"] for s in stats]])
    ax.errorbar(x, rate, yerr=err, marker="o", capsize=3)
    ax.set_xticks(x, [json.dumps(s["values"][p]) for s in stats])
    ax.set_xlabel(p)
    ax.set_ylabel("success rate (95 % Wilson)")
    ax.set_ylim(-0.05, 1.05)
    return fig


def _distribution(key: str, name: str, unit: str, stats: Stats,
                  manifest: dict[str, Any]) -> Any:
    """Per cell, the distribution of ``key`` (convergence times, Fiedler minima)."""
    import matplotlib.pyplot as plt
    import numpy as np

    paths = list(manifest["grid"])
    labels = [", ".join(json.dumps(s["values"][p]) for p in paths) or "all" for s in stats]
    data = [s[key] for s in stats]
    fig, ax = plt.subplots(figsize=(max(4.0, 0.45 * len(stats) + 1.5), 3.2))
    ax.boxplot([d if d else [np.nan] for d in data], showfliers=True)
    ax.set_xticks(range(1, len(stats) + 1), labels, rotation=60, ha="right", fontsize=7)
    ax.set_xlabel(", ".join(paths) or "cell")
    ax.set_ylabel(f"{name} ({unit})" if unit else name)
    ax.set_title(f"{manifest['name']}: {name} per cell", fontsize=9)
    return fig
