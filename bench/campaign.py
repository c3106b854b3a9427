"""Campaign benchmarks (not timed tests): what Dask costs per run, what a second worker
buys, and a campaign of 10,000 short runs end to end.

    nice -n 10 .venv/bin/python bench/campaign.py            # all three (~2 min on 2 cores)
    nice -n 10 .venv/bin/python bench/campaign.py --quick    # smaller sizes
    nice -n 10 .venv/bin/python bench/campaign.py --only speedup   # one part again

Each part prints its figures with the 1-minute load average when it ended: on this
2-core machine anything else running shows there, and the speedup needs it low.

* ``overhead``: N short uf_formation runs (2 ticks) in one process, each parsed
  with its seed and run with ``run_inprocess`` (the bare cost), against the same
  runs through the campaign's machinery on a LocalCluster of 1 worker (submit,
  as_completed, the row, the journal), timed from the first submit to the last
  row (the cluster's start-up is reported apart). Goal: <= 20 ms per run.
* ``speedup``: longer runs (50 ticks) on 1 worker and on 2 workers. Goal: >= 1.6x.
* ``ten_thousand``: `tether campaign` with 10,000 runs of 1 tick, end to end (a
  subprocess: cluster start-up, checking, runs, table, summary, figures).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
PARTS = ("overhead", "speedup", "ten_thousand")


def scenario(duration: float) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load((ROOT / "scenarios" / "uf_formation.yaml").read_text())
    doc["time"]["duration"] = duration
    return doc


def bare(doc: dict[str, Any], n: int) -> float:
    from tether_orchestrator.inprocess import run_inprocess
    from tether_orchestrator.sweep import seeded_variant
    from tether_schemas.loading import parse_scenario

    started = time.perf_counter()
    for seed in range(n):
        run_inprocess(parse_scenario(seeded_variant(doc, seed)))
    return (time.perf_counter() - started) / n


def on_dask(doc: dict[str, Any], n: int, workers: int) -> tuple[float, float]:
    """(seconds per run through Dask and the journal, cluster start-up seconds)."""
    from distributed import Client, LocalCluster

    from tether_campaign.runner import RunSpec, execute
    from tether_campaign.store import Store

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client, tempfile.TemporaryDirectory() as tmp:
        client.run(_warm)  # imports on every worker, as a campaign's first runs pay
        startup = time.perf_counter() - t0
        store = Store.open(Path(tmp), {"fingerprint": "bench", "grid": {}, "cells": [{}]})
        specs = [RunSpec(cell=0, seed=s) for s in range(n)]
        started = time.perf_counter()
        for row in execute(client, "bench", specs, {0: doc}):
            store.add(row)
        per_run = (time.perf_counter() - started) / n
        store.close()
    return per_run, startup


def _warm() -> None:
    import tether_campaign.runner  # noqa: F401
    import tether_orchestrator.inprocess  # noqa: F401
    import tether_schemas.loading  # noqa: F401


def ten_thousand(n: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "s.yaml").write_text(yaml.safe_dump(scenario(0.1)))
        (d / "c.yaml").write_text(yaml.safe_dump({
            "name": "ten-thousand", "scenario": "s.yaml", "seeds": {"first": 0, "count": n}}))
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tether_cli.main", "campaign", str(d / "c.yaml"),
                        "--out", str(d / "out"), "-q"], check=True)
        wall = time.perf_counter() - started
        import pyarrow.parquet as pq

        rows = pq.read_table(d / "out" / "results.parquet").num_rows
        size = (d / "out" / "results.parquet").stat().st_size
        journal = (d / "out" / "runs.jsonl").stat().st_size
    return {"runs": rows, "wall_s": round(wall, 1), "runs_per_s": round(rows / wall, 1),
            "results_parquet_bytes": size, "runs_jsonl_bytes": journal}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--only", action="append", choices=PARTS, default=None,
                   help="run only these parts (again, e.g. when the machine is quieter)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    parts = args.only or list(PARTS)
    n_short, n_long, n_big = (60, 40, 1000) if args.quick else (300, 120, 10_000)
    out: dict[str, Any] = {}
    if "overhead" in parts:
        short = scenario(0.2)
        b = bare(short, n_short)
        d1, startup = on_dask(short, n_short, 1)
        out["overhead"] = {"runs": n_short, "bare_ms": round(1e3 * b, 2),
                           "campaign_1_worker_ms": round(1e3 * d1, 2),
                           "overhead_ms": round(1e3 * (d1 - b), 2),
                           "cluster_startup_s": round(startup, 2)}
        _report(out, "overhead")
    if "speedup" in parts:
        long = scenario(5.0)
        one, _ = on_dask(long, n_long, 1)
        two, _ = on_dask(long, n_long, 2)
        out["speedup"] = {"runs": n_long, "one_worker_ms": round(1e3 * one, 1),
                          "two_workers_ms": round(1e3 * two, 1),
                          "speedup": round(one / two, 2)}
        _report(out, "speedup")
    if "ten_thousand" in parts:
        out["ten_thousand"] = ten_thousand(n_big)
        _report(out, "ten_thousand")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


def _report(out: dict[str, Any], part: str) -> None:
    """Print a part's figures with the 1-minute load average when it ended (2 cores: a
    load above ~0.5 means something else was running)."""
    out[part]["load_avg_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps({part: out[part]}), flush=True)

if __name__ == "__main__":
    sys.exit(main())
