"""Fault timings of distributed runs: detection and restart of killed agents, stalls.

`python bench/faults.py [--kills 5] [--runs 1] [--stall 2.0] [--deadline 0.3] [--out FILE]`

Each run is `tether run` as a user runs it (forked world, agents, recorder), on
the rendezvous scenario, and every timing is read from its events.jsonl: each
line has ``wall``, the Unix time it was recorded, and the supervisor stamps its
own events (fault_injected, agent_died, agent_restarted) when it acts.

* **kills**: ``--kills`` kill_agent faults per run on distinct agents,
  ``--spacing`` simulated seconds apart (far enough for each restart to be over
  before the next kill). Per kill: *detect* = from the kill until the world
  records agent_lost (the dead agent's liveliness token is gone and the
  lock-step stops waiting for it), in seconds and in the world's mean tick
  times; *noticed* = until the supervisor records agent_died; *respawned* =
  until agent_restarted (the back-off included); *back* = until the world
  records agent_alive again: the restart time, a fresh interpreter's start-up
  included; *absent_ticks* = the ticks the world ran without the agent;
  *late_ticks* = how many ticks after its ``at`` the kill landed (the
  supervisor acts on the last state it has seen).
* **stalls**: one stall_agent of ``--stall`` wall seconds per lock-step miss
  policy (hold, zero, abort) with a deadline of ``--deadline`` s: the missed
  deadlines, how long after the stall the first miss was recorded (or the
  run aborted), and how the run ended.

JSON on stdout (or ``--out FILE``); progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "scenarios" / "unicycle_rendezvous.yaml"
POLICIES = ("hold", "zero", "abort")
Doc = dict[str, Any]


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def tether_run(doc: Doc, tmp: Path, name: str, no_recorder: bool) -> tuple[Doc, list[Doc]]:
    """`tether run` ``doc``; its metrics.json and events.jsonl."""
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp / name
    argv = [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out", str(out), "-q"]
    result = subprocess.run(argv + (["--no-recorder"] if no_recorder else []), cwd=ROOT,
                            capture_output=True, text=True, timeout=1800)
    if not (out / "metrics.json").exists():
        raise SystemExit(f"{name}: tether run failed ({result.returncode}):\n{result.stderr}")
    metrics = json.loads((out / "metrics.json").read_text())
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    return metrics, events


def _first(events: list[Doc], kind: str, agent: str, after: float) -> Doc:
    """The first event of ``kind`` about ``agent`` recorded after wall time ``after``."""
    for e in events:
        if e["wall"] > after and e["kind"] == kind and \
                (e.get("agent") == agent or agent in e.get("agents", ())):
            return e
    raise LookupError(f"no {kind} event for {agent} after wall time {after}")


def kill_timings(events: list[Doc], kill: Doc, since: float, at: float, dt: float) -> Doc:
    """The timings (module docstring) of ``kill``, scheduled at ``at``; ``events`` are in
    wall-time order (the file is in the order the world recorded them: the
    supervisor's events reach it over the bus, after the world's own agent_lost)."""
    agent, w0 = kill["agent"], kill["wall"]
    lost = _first(events, "agent_lost", agent, since)
    died = _first(events, "agent_died", agent, since)
    restarted = _first(events, "agent_restarted", agent, since)
    alive = _first(events, "agent_alive", agent, restarted["wall"])
    return {"agent": agent, "at": at,
            # the supervisor acts on the last state it has seen, a few ticks behind
            "late_ticks": lost["tick"] - round(at / dt),
            "detect_s": lost["wall"] - w0, "noticed_s": died["wall"] - w0,
            "respawned_s": restarted["wall"] - w0, "back_s": alive["wall"] - w0,
            "startup_s": alive["wall"] - restarted["wall"],
            "absent_ticks": alive["tick"] - lost["tick"], "alive_wall": alive["wall"]}


def kill_runs(args: argparse.Namespace, tmp: Path) -> list[Doc]:
    rows = []
    for run in range(args.runs):
        doc = yaml.safe_load(BASE.read_text())
        agents = [a["id"] for a in doc["agents"]][1:]  # r0, the informed robot, is spared
        victims = [agents[k % len(agents)] for k in range(args.kills)]
        doc["time"]["duration"] = args.spacing * (args.kills + 1)
        doc["time"]["realtime"] = args.realtime
        doc["faults"] = [{"kind": "kill_agent", "agent": a, "at": args.spacing * (k + 1)}
                         for k, a in enumerate(victims)]
        metrics, events = tether_run(doc, tmp, f"kills-{run}", args.no_recorder)
        if metrics["status"] != "completed":
            raise SystemExit(f"kills-{run}: the run {metrics['status']}: {metrics.get('reason')}")
        events.sort(key=lambda e: e["wall"])
        tick_s = metrics["wall_time_s"] / metrics["ticks"]
        kills = [e for e in events if e["kind"] == "fault_injected"
                 and e.get("fault") == "kill_agent"]
        since: dict[str, float] = {}
        for kill, fault in zip(kills, doc["faults"], strict=True):
            row = kill_timings(events, kill, since.get(kill["agent"], 0.0), fault["at"],
                               doc["time"]["dt"])
            since[kill["agent"]] = row.pop("alive_wall")
            rows.append({"run": run, **row, "detect_ticks": row["detect_s"] / tick_s,
                         "tick_s": tick_s,
                         "missed_deadlines": metrics["missed_deadlines"]})
            _say(f"kill of {row['agent']}: detected in {row['detect_s'] * 1e3:.2f} ms, "
                 f"back after {row['back_s']:.2f} s ({row['absent_ticks']} ticks)")
    return rows


def stall_run(args: argparse.Namespace, tmp: Path, policy: str) -> Doc:
    doc = yaml.safe_load(BASE.read_text())
    doc["time"]["duration"] = 60.0
    doc["lockstep"] = {"deadline": args.deadline, "on_miss": policy}
    doc["faults"] = [{"kind": "stall_agent", "agent": "r1", "at": 5.0,
                      "duration": args.stall}]
    metrics, events = tether_run(doc, tmp, f"stall-{policy}", args.no_recorder)
    events.sort(key=lambda e: e["wall"])
    stall = next(e for e in events if e["kind"] == "fault_injected")
    misses = [e for e in events if e["kind"] == "deadline_missed" and e["agent"] == "r1"]
    end = next((e for e in events if e["kind"] == "fault_end"), None)
    stop = next(e for e in events if e["kind"] == "run_stop")
    row = {
        "policy": policy, "status": metrics["status"], "ticks": metrics["ticks"],
        "missed_deadlines": metrics["missed_deadlines"],
        "expected_misses": args.stall / args.deadline,
        "first_miss_s": misses[0]["wall"] - stall["wall"] if misses else None,
        "stalled_s": end["wall"] - stall["wall"] if end else None,
        "aborted_after_s": stop["wall"] - stall["wall"] if metrics["status"] == "aborted"
        else None,
        "commands_dropped": metrics.get("commands_dropped"),
        "reason": metrics.get("stop_reason") or metrics.get("reason", ""),
    }
    _say(f"stall, on_miss {policy}: {row['missed_deadlines']} missed, {row['status']}")
    return row


def summary(rows: list[Doc]) -> Doc:
    keys = [k for k in rows[0] if k.endswith(("_s", "_ticks"))] if rows else []
    return {k: {"median": statistics.median(r[k] for r in rows),
                "max": max(r[k] for r in rows)} for k in keys}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=5, help="kills per run (default 5)")
    parser.add_argument("--runs", type=int, default=1, help="runs with kills (default 1)")
    parser.add_argument("--spacing", type=float, default=200.0,
                        help="simulated seconds between kills (default 200)")
    parser.add_argument("--realtime", type=float, default=0.0,
                        help="the runs' time.realtime (default 0: as fast as they go)")
    parser.add_argument("--stall", type=float, default=2.0,
                        help="wall seconds of the stall_agent runs (default 2)")
    parser.add_argument("--deadline", type=float, default=0.3,
                        help="lock-step deadline of the stall runs, s (default 0.3)")
    parser.add_argument("--no-recorder", action="store_true", help="runs without the recorder")
    parser.add_argument("--keep", type=Path, default=None,
                        help="keep the run directories in this folder")
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here")
    args = parser.parse_args()
    if args.kills < 1 or args.kills > 15 or args.runs < 1:
        parser.error("--kills must be 1-15 (5 agents, 3 restarts each) and --runs >= 1")
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        load = os.getloadavg()
        started = time.perf_counter()
        kills = kill_runs(args, tmp)
        stalls = [stall_run(args, tmp, policy) for policy in POLICIES]
    result = {
        "machine": f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, "
                   f"Python {platform.python_version()}",
        "load_average_before": load,
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "kills": {"summary": summary(kills), "each": kills},
        "stalls": stalls,
        "wall_s": time.perf_counter() - started,
    }
    text = json.dumps(result, indent=2)
    if args.out:
        args.out.write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
