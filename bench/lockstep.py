"""Tick rates of one scenario in one run: bare Zenoh lock-step loop, distributed, in-process.

`python bench/lockstep.py [SCENARIO] [--repeat 3] [--json OUT]`

* **bare**: the same process count (a world and one process per agent), the
  same keys, the same messages (the scenario's tick-0 sensor payloads and a
  command payload, byte for byte) and the same lock-step (publish every
  sensor, wait for every command, publish a state), with no computation: the
  agents echo a fixed command, the world integrates nothing.
* **distributed**: `tether run` as a user runs it (fork-started world and
  agents, one per process), ticks per second of the world's clock.
* **inprocess**: the reference runner, no bus.

Reports the median of ``--repeat`` runs each, the ratios, and the start-up
time (first liveliness wait until the start) of the distributed runs.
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
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from tether_bus import keys
from tether_bus.codec import pack, sensor_message
from tether_bus.config import ZenohOptions, fast_publisher, open_session
from tether_orchestrator.distributed import run_distributed
from tether_orchestrator.inprocess import run_inprocess
from tether_orchestrator.starters import Children, free_port
from tether_schemas.loading import load_scenario
from tether_world.rundir import RunDirectory
from tether_world.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent


def _echo_agent(run: str, agent: str, reply: bytes, opts: ZenohOptions) -> int:

    from tether_bus.process import service_setup

    service_setup()
    with open_session(opts) as session:
        pub = fast_publisher(session, keys.command(run, agent))
        with session.declare_subscriber(keys.sensor(run, agent), lambda s: pub.put(reply)):
            token = session.liveliness().declare_token(keys.alive(run, "agent", agent))
            done = threading.Event()
            with session.declare_subscriber(keys.control(run), lambda s: done.set()):
                done.wait()
            token.undeclare()
    return 0


class _Counter:
    """Commands received this tick, counted on zenoh's thread, awaited on ours."""

    def __init__(self) -> None:
        self.got = 0
        self.cond = threading.Condition()

    def hit(self, _sample: Any) -> None:
        with self.cond:
            self.got += 1
            self.cond.notify()

    def reset(self) -> None:
        with self.cond:
            self.got = 0

    def wait(self, n: int) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.got >= n, timeout=10)


def _bare_world(run: str, n: int, ticks: int, payloads: tuple[list[bytes], bytes],
                opts: ZenohOptions, out: Path) -> int:
    sensors, state = payloads
    agent_ids = [f"a{k}" for k in range(n)]
    with open_session(opts) as session:
        pubs = [fast_publisher(session, keys.sensor(run, a)) for a in agent_ids]
        state_pub = fast_publisher(session, keys.state(run))
        counter = _Counter()
        alive: set[str] = set()
        with (
            session.declare_subscriber(keys.all_commands(run), counter.hit),
            session.liveliness().declare_subscriber(
                keys.alive_all(run), lambda s: alive.add(str(s.key_expr)), history=True),
        ):
            end = time.monotonic() + 30
            while len(alive) < n and time.monotonic() < end:
                time.sleep(0.01)  # start-up only; not part of the measurement
            start = time.perf_counter()
            for _ in range(ticks):
                counter.reset()
                for pub, payload in zip(pubs, sensors, strict=True):
                    pub.put(payload)
                counter.wait(n)
                state_pub.put(state)
            elapsed = time.perf_counter() - start
        session.put(keys.control(run), b"stop")
    out.write_text(str(ticks / elapsed))
    return 0


def bare(scenario_path: Path, ticks: int) -> float:
    """Ticks per second of the bare lock-step loop for the scenario's shape.

    Every process of it is forked from this one, which itself never opens a
    zenoh session (so that the distributed run after it can fork too).
    """
    scenario = load_scenario(scenario_path)
    sim = Simulation(scenario)
    sensors = [pack(sensor_message(r)) for r in sim.readings()]
    reply = pack({"kind": "command", "tick": 0, "control": [0.0, 0.0], "phi": 0.0})
    state = pack({"kind": "state", "tick": 0, "pose": sim.pose.tolist(),
                  "control": sim.pose[:, :2].tolist()})
    run = f"bench-{time.monotonic_ns()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    agent_opts = ZenohOptions(connect=(endpoint,))
    tmp = Path(tempfile.mkdtemp())
    children = Children(tmp / "logs")
    n = len(sensors)
    try:
        world = children.fork("world", lambda: _bare_world(
            run, n, ticks, (sensors, state), ZenohOptions(listen=(endpoint,)), tmp / "rate"))
        for k in range(n):
            children.fork(f"a{k}", lambda k=k: _echo_agent(run, f"a{k}", reply, agent_opts))
        children.wait(world, timeout=600)
    finally:
        children.stop_all()
    return float((tmp / "rate").read_text())


def distributed(scenario_path: Path) -> tuple[float, float]:
    scenario = load_scenario(scenario_path)
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_distributed(scenario, RunDirectory.create(Path(tmp)), ZenohOptions())
    return float(outcome.metrics["ticks_per_s"]), float(outcome.metrics["startup_s"])


def inprocess(scenario_path: Path) -> float:
    _, outcome = run_inprocess(load_scenario(scenario_path))
    return float(outcome.metrics["ticks_per_s"])


def measure(kind: str, scenario: Path) -> None:
    """One measurement, printed as JSON (run in a fresh process by :func:`main`)."""
    if kind == "bare":
        result = {"rate": bare(scenario, load_scenario(scenario).time.ticks)}
    elif kind == "distributed":
        rate, startup = distributed(scenario)
        result = {"rate": rate, "startup": startup}
    else:
        result = {"rate": inprocess(scenario)}
    print(json.dumps(result))


def _fresh(kind: str, scenario: Path) -> dict[str, float]:
    """Each measurement in its own process: a process that has opened a zenoh session
    can no longer fork services (zenoh is not fork-safe), and nothing carries over."""
    out = subprocess.run([sys.executable, __file__, str(scenario), "--measure", kind],
                         capture_output=True, text=True, check=True, timeout=900)
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path,
                        default=ROOT / "scenarios" / "uf_formation.yaml")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--measure", choices=["bare", "distributed", "inprocess"],
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        measure(args.measure, args.scenario)
        return
    ticks = load_scenario(args.scenario).time.ticks
    rows: dict[str, list[float]] = {"bare": [], "distributed": [], "inprocess": [], "startup": []}
    for k in range(args.repeat):
        for kind in ("bare", "distributed", "inprocess"):
            got = _fresh(kind, args.scenario)
            rows[kind].append(got["rate"])
            if "startup" in got:
                rows["startup"].append(got["startup"])
        print(f"run {k + 1}: " + ", ".join(f"{key} {v[-1]:.3g}" for key, v in rows.items()),
              flush=True)
    med = {k: statistics.median(v) for k, v in rows.items()}
    result = {
        "scenario": str(args.scenario.relative_to(ROOT) if args.scenario.is_relative_to(ROOT)
                        else args.scenario),
        "ticks": ticks, "repeat": args.repeat, "median": med, "runs": rows,
        "distributed_over_bare": med["distributed"] / med["bare"],
        "inprocess_over_bare": med["inprocess"] / med["bare"],
        "machine": f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, "
                   f"Python {platform.python_version()}, numpy {np.__version__}",
    }
    print()
    print("| loop | ticks/s (median) | vs bare |")
    print("|---|---|---|")
    for key in ("bare", "distributed", "inprocess"):
        print(f"| {key} | {med[key]:.1f} | {med[key] / med['bare']:.2f} |")
    print(f"\nstart-up until the first tick (distributed): {med['startup']:.2f} s (median)")
    print(f"machine: {result['machine']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
