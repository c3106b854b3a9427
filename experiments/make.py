"""Run the experiments' campaigns and write docs/experiments.md from their tables.

    nice -n 10 .venv/bin/python experiments/make.py          # run what is missing, then write

Each campaign runs into experiments/results/NAME (resumable: a second call runs
nothing and only rewrites the page); the figures are copied to docs/experiments/.
Experiments 3 and 4 choose per placement (the informed robot from the initial graph;
`task.initial_graph`), which a campaign's grid cannot express: they are the scripts
experiments/informed.py and experiments/initial_graph.py, run from here too (each
reuses its experiments/results/NAME/runs.json when it has the seeds).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGNS = {"gain-dt": "gain_dt.yaml", "faults": "faults.yaml"}
SCRIPTS = {"informed": "informed.py", "initial-graph": "initial_graph.py",
           "connectivity": "connectivity.py"}
LAMBDA_MAX = 6.77  # the desired graph's largest Laplacian eigenvalue (uf_formation.yaml)


def run(name: str, file: str) -> Path:
    out = ROOT / "experiments" / "results" / name
    subprocess.run([sys.executable, "-m", "tether_cli.main", "campaign",
                    str(ROOT / "experiments" / file), "--out", str(out)], check=True)
    return out


def boundary(rows: list[dict[str, Any]]) -> list[str]:
    """Per dt: the largest K at which most runs succeed and the smallest at which most fail,
    against the linearised bound K < 1 / (dt lambda_max)."""
    lines = ["| dt | largest K with success >= 50 % | smallest larger K below 50 % | K dt "
             "there | linearised bound K < 1/(dt lambda_max) |", "|---|---|---|---|---|"]
    for dt in sorted({r["time.dt"] for r in rows}):
        rate = {}
        for k in sorted({r["task.gain"] for r in rows}):
            mine = [r for r in rows if r["time.dt"] == dt and r["task.gain"] == k]
            rate[k] = sum(r["success"] for r in mine) / len(mine)
        good = [k for k, v in rate.items() if v >= 0.5]
        last = max(good) if good else None
        bad = [k for k, v in rate.items() if v < 0.5 and (last is None or k > last)]
        first_bad = min(bad) if bad else None
        lines.append(f"| {dt} | {last if last is not None else '–'} | "
                     f"{first_bad if first_bad is not None else '–'} | "
                     f"{'–' if first_bad is None else f'{first_bad * dt:.3g}'} | "
                     f"{1 / (dt * LAMBDA_MAX):.3g} |")
    return lines


def main() -> int:
    import argparse

    from tether_campaign.store import read_table

    p = argparse.ArgumentParser(description="run the experiments, write docs/experiments.md")
    p.add_argument("--only", action="append", choices=[*CAMPAIGNS, *SCRIPTS], default=None,
                   help="run only these campaigns (the others' sections say so)")
    only = p.parse_args().only or [*CAMPAIGNS, *SCRIPTS]
    docs = ROOT / "docs" / "experiments"
    missing = ("*Not measured in the last run of experiments/make.py (run it without "
               "--only).*")
    sections: dict[str, tuple[list[dict[str, Any]], str, str]] = {
        name: ([], missing, "") for name in CAMPAIGNS}
    for name, file in CAMPAIGNS.items():
        if name not in only:
            continue
        out = run(name, file)
        rows, _ = read_table(out)
        (docs / name).mkdir(parents=True, exist_ok=True)
        for png in (out / "figures").glob("*.png"):
            shutil.copy(png, docs / name / png.name)
        table = (out / "summary.md").read_text().split("\n", 2)[2]
        figures = "\n".join(f"![{p.stem}](experiments/{name}/{p.name})"
                            for p in sorted((docs / name).glob("*.png")))
        sections[name] = (rows, table, figures)
    template = (ROOT / "experiments" / "experiments.md.in").read_text()
    rows, table, figures = sections["gain-dt"]
    page = template.replace("{gain_dt_table}", table).replace("{gain_dt_figures}", figures)
    page = page.replace("{gain_dt_boundary}", "\n".join(boundary(rows)) if rows else missing)
    rows, table, figures = sections["faults"]
    page = page.replace("{faults_table}", table).replace("{faults_figures}", figures)
    for name, script in SCRIPTS.items():
        text = missing
        if name in only:
            subprocess.run([sys.executable, str(ROOT / "experiments" / script)], check=True)
            text = (ROOT / "experiments" / "results" / name / "section.md").read_text()
        page = page.replace("{" + name.replace("-", "_") + "_section}", text)
    (ROOT / "docs" / "experiments.md").write_text(page)
    print(f"wrote {ROOT / 'docs' / 'experiments.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
