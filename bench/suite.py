"""Tether's benchmark suite: every figure of the README's results table, in one run.

    python bench/suite.py                 # the full suite (about 3 min on 2 cores)
    python bench/suite.py --repeat 3 --out bench/results   # the README's table (9 min)
    python bench/suite.py --quick         # small sizes, a smoke test (~1 min)
    python bench/suite.py --only uf peers # uf_formation against HELICS's and Mosaik's loops

Measures, on the machine it runs on, each figure in a fresh process:

* ``uf``: the bare Zenoh lock-step loop with uf_formation's processes and
  messages (20 agent processes, a state sink standing in for the recorder),
  the distributed run with and without the recorder, and the in-process run;
* ``peers``: the bare lock-step loops of HELICS (ipc, tcp and zmq cores) and Mosaik
  with the same processes and ticks (bench/peers.py; the ``bench`` extra), each
  run between two ``uf`` rows;
* ``scale``: generated grid formations (and rendezvous) of N agents over P
  agent-host processes, per-agent and per-host wire, each against the bare
  loop with the same processes and messages, with the recorder on; and the
  in-process runner up to 10,000 agents;
* ``sensing``: the world's sensing time per tick against N, k-d tree and all pairs;
* ``learn``: steps/s of the PettingZoo environment (tether.envs) over uf_formation and
  the largest grid, against the in-process run of the same scenario;
* memory (peak resident set) of every service, and whether the recorder's
  stays flat over a long run; start-up time until the first tick.

Writes DIR/results.json, DIR/results.md (the table) and DIR/rate_vs_n.png.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from peers import missing, missing_message  # noqa: E402
from report import markdown, plot  # noqa: E402

GROUPS = ("uf", "peers", "messages", "learn", "scale", "big", "sensing", "memory")


def measure(spec: dict[str, Any]) -> dict[str, Any]:
    started = time.perf_counter()
    out = subprocess.run([sys.executable, str(HERE / "measure.py"), json.dumps(spec)],
                         capture_output=True, text=True, timeout=3600, cwd=HERE.parent)
    if out.returncode != 0:
        tail = out.stderr.strip().splitlines()[-1:] or ["(no output)"]
        return {"error": tail[0], "spec": spec}
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    result["spec"] = spec
    result["wall_s"] = round(time.perf_counter() - started, 1)
    return result


def median_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The repeat with the median figure (rate, or sensing time); all of them in "all"."""
    good = [r for r in rows if "error" not in r]
    if not good:
        return rows[0]

    def figure(r: dict[str, Any]) -> float:
        return float(r.get("rate", r.get("tree_ms", 0.0)))

    good.sort(key=figure)
    return good[(len(good) - 1) // 2] | {"all": [figure(r) for r in good]}


def duration_for(n: int) -> float:
    """Simulated seconds per scale run: enough ticks for a steady rate, a few s of wall."""
    return 10.0 if n <= 100 else 5.0 if n <= 300 else 3.0 if n <= 1000 else 2.0


Step = tuple[str, dict[str, Any]]  # (table group, measurement spec)
PEER_CORES = ("ipc", "tcp", "zmq")  # HELICS's: shared memory (its fastest here), sockets


def plan(sizes: list[int], hosts: int, big: list[int], quick: bool) -> list[Step]:
    uf = {"file": "scenarios/uf_formation.yaml"}
    if quick:
        uf = {"task": "formation", "n": 20, "duration": 2.0}
    # Issue 25: the peers' bare loops with uf_formation's processes and ticks, each next
    # to one of Tether's uf rows, so that a drift in the machine's load reaches both.
    peers: list[Step] = [("peers", {"kind": "peer", "peer": "helics", "core": core, **uf})
                         for core in PEER_CORES] + [("peers", {"kind": "peer",
                                                                "peer": "mosaik", **uf})]
    ours: list[Step] = [
        ("uf", {"kind": "bare", **uf, "recorder": True}),
        ("uf", {"kind": "bare", **uf}),
        ("uf", {"kind": "run", "mode": "distributed", **uf, "recorder": True}),
        ("uf", {"kind": "run", "mode": "distributed", **uf}),
    ]
    steps: list[Step] = [s for pair in zip(ours, peers, strict=True) for s in pair]
    steps += [
        ("uf", {"kind": "run", "mode": "inprocess", **uf}),
        # the same run, every agent sending a 64-byte message every tick (issue 21)
        ("messages", {"kind": "run", "mode": "distributed", **uf, "messages": 64}),
        # the PettingZoo environment over the same scenario (issue 23), against in-process
        ("learn", {"kind": "env", **uf}),
        ("learn", {"kind": "env", **uf, "policy": True}),
        ("learn", {"kind": "env", **uf, "actions": "random"}),
    ]
    for n in sizes:
        per = max(1, -(-n // hosts))
        grid = {"task": "formation", "n": n, "duration": duration_for(n)}
        for wire in ("per-agent", "per-host"):
            common = {"per_process": per, "wire": wire, "recorder": True, **grid}
            steps.append(("scale", {"kind": "bare", **common}))
            steps.append(("scale", {"kind": "run", "mode": "distributed", **common}))
        steps.append(("scale", {"kind": "run", "mode": "inprocess", **grid}))
        ren = {"task": "rendezvous", "n": n, "duration": duration_for(n)}
        steps.append(("scale", {"kind": "run", "mode": "distributed", "per_process": per,
                                "wire": "per-host", "recorder": True, **ren}))
        steps.append(("scale", {"kind": "run", "mode": "inprocess", **ren}))
    if sizes:  # the recorder's cost at the largest size, per-host wire
        n = sizes[-1]
        # The rendezvous graph changes every tick (the formation's hardly): lambda_2's
        # share of the gap between them, with it every 10th tick.
        steps.append(("scale", {"kind": "run", "mode": "distributed", "per_process": -(-n // hosts),
                                "wire": "per-host", "recorder": True, "task": "rendezvous",
                                "n": n, "duration": duration_for(n), "fiedler_every": 10}))
        steps.append(("scale", {"kind": "run", "mode": "distributed", "task": "formation", "n": n,
                                "duration": duration_for(n), "per_process": -(-n // hosts),
                                "wire": "per-host"}))
        for extra in ({}, {"policy": True}, {"actions": "random"}):
            steps.append(("learn", {"kind": "env", "task": "formation", "n": n,
                                    "duration": duration_for(n), **extra}))
        steps.append(("messages", {"kind": "run", "mode": "distributed", "per_process":
                                   -(-n // hosts), "wire": "per-host", "recorder": True,
                                   "task": "formation", "n": n, "duration": duration_for(n),
                                   "messages": 64}))
    for n in big:
        grid = {"task": "formation", "n": n, "duration": duration_for(n)}
        for every in (1, 10):
            steps.append(("big", {"kind": "run", "mode": "inprocess", **grid,
                                  "fiedler_every": every}))
        steps.append(("big", {"kind": "bare", **grid, "per_process": -(-n // hosts),
                              "wire": "per-host"}))
        steps.append(("big", {"kind": "run", "mode": "distributed", **grid,
                              "per_process": -(-n // hosts), "wire": "per-host",
                              "fiedler_every": 10}))
    for n in ([30, 100, 300] if quick else [100, 300, 1000, 3000, 10000]):
        steps.append(("sensing", {"kind": "sensing", "task": "formation", "n": n,
                                  "duration": 2.0}))
    long_run = {"task": "formation", "n": 20, "duration": 20.0 if quick else 300.0}
    steps.append(("memory", {"kind": "run", "mode": "distributed", **long_run,
                             "recorder": True}))
    return steps


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "?"


def machine() -> dict[str, Any]:
    import numpy as np

    cpu = next((line.split(":", 1)[1].strip() for line in
                Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor())
    mem = next((int(line.split()[1]) // 1024 for line in
                Path("/proc/meminfo").read_text().splitlines()
                if line.startswith("MemTotal")), 0)
    return {"cpu": cpu, "cores": len(os.sched_getaffinity(0)), "memory_mb": mem,
            "python": platform.python_version(), "numpy": np.__version__,
            "zenoh": _version("eclipse-zenoh"), "kernel": platform.release(),
            "helics": _version("helics"), "mosaik": _version("mosaik")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[1:]))
    parser.add_argument("--out", type=Path, default=None,
                        help="directory for results.json, results.md, rate_vs_n.png (default "
                             "runs/bench-TIME; the committed reference is updated only by "
                             "an explicit --out bench/results)")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes and short runs: checks the suite, not the machine")
    parser.add_argument("--sizes", type=int, nargs="+", default=None, metavar="N",
                        help="agent counts of the scale curves (default 20 100 300 1000)")
    parser.add_argument("--hosts", type=int, default=4, metavar="P",
                        help="agent-host processes of the scale runs (default 4)")
    parser.add_argument("--big", type=int, nargs="*", default=None, metavar="N",
                        help="agent counts of the largest runs (default 10000)")
    parser.add_argument("--repeat", type=int, default=1, metavar="K",
                        help="run every measurement K times and keep the median (default 1)")
    parser.add_argument("--only", nargs="+", default=None, metavar="GROUP",
                        choices=GROUPS, help="measure only these groups of the table "
                        f"({', '.join(GROUPS)}; default all)")
    args = parser.parse_args()
    sizes = args.sizes or ([20, 60] if args.quick else [20, 100, 300, 1000])
    big = args.big if args.big is not None else ([200] if args.quick else [10000])
    steps = [s for s in plan(sizes, args.hosts, big, args.quick)
             if args.only is None or s[0] in args.only]
    if any(group == "peers" for group, _ in steps) and (gone := missing()):
        print(f"{missing_message(gone)} Measuring the rest without them.", flush=True)
        steps = [s for s in steps if s[0] != "peers"]
    if args.out is None:  # a smoke run must not replace the reference results
        args.out = Path("runs") / time.strftime("bench-%Y%m%d-%H%M%S")
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": machine(), "hosts": args.hosts, "quick": args.quick,
                               "command": " ".join(["python", "bench/suite.py", *sys.argv[1:]]),
                               "when": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": []}
    for k, (group, spec) in enumerate(steps, 1):
        label = " ".join(f"{key}={value}" for key, value in spec.items() if key != "kind")
        print(f"[{k}/{len(steps)}] {group}: {spec['kind']} {label}", flush=True)
        row = median_of([measure(spec) for _ in range(args.repeat)]) | {"group": group}
        results["rows"].append(row)
        shown = row.get("error") or f"{row.get('rate', row.get('tree_ms', 0)):.4g}"
        print(f"    -> {shown}", flush=True)
        (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "results.md").write_text(markdown(results))
    plot(results, args.out / "rate_vs_n.png")
    print(markdown(results))
    print(f"written: {args.out}/results.json, results.md, rate_vs_n.png")
    return 1 if any("error" in r for r in results["rows"]) else 0


if __name__ == "__main__":
    raise SystemExit(main())
