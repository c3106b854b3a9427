"""One measurement of the benchmark suite, run in a fresh process (bench/suite.py).

A process that has opened a zenoh session can no longer fork services (zenoh is
not fork-safe), so every measurement gets its own interpreter, and nothing
carries over from one to the next.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from scenarios import GENERATORS  # noqa: E402

ROOT = HERE.parent


def scenario_doc(spec: dict[str, Any]) -> dict[str, Any]:
    """The scenario a spec names: a file, or a generated grid of ``n`` agents."""
    if "file" in spec:
        doc: dict[str, Any] = yaml.safe_load((ROOT / spec["file"]).read_text())
    else:
        doc = GENERATORS[spec["task"]](spec["n"], duration=spec["duration"])
    if "fiedler_every" in spec:
        doc["metrics"] = {"fiedler_every": spec["fiedler_every"]}
    if spec.get("messages"):  # bench/talk.py: the same law, and a message every tick
        doc["task"]["controller"] = {"use": "talk:Talking",
                                     "params": {"size": spec["messages"]}}
        doc["network"] = {"max_message_bytes": max(256, spec["messages"])}
    return doc


def _rss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _role(pid: int) -> str | None:
    """A service's name, from the log file its stdout goes to (logs/NAME.log)."""
    try:
        target = os.readlink(f"/proc/{pid}/fd/1")
    except OSError:
        return None
    return Path(target).stem if "/logs/" in target else None


def _children(parent: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == parent:
                    out.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


class RssSampler:
    """Resident memory of a run's services, sampled every ``period`` s while it runs."""

    def __init__(self, parent: int, period: float = 0.25) -> None:
        self.parent, self.period = parent, period
        self.samples: dict[str, list[tuple[float, int]]] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.start = time.monotonic()
        self.thread.start()

    def _loop(self) -> None:
        while not self.stop.wait(self.period):
            for pid in _children(self.parent):
                role = _role(pid)
                if role is not None:
                    self.samples.setdefault(role, []).append(
                        (time.monotonic() - self.start, _rss_kb(pid)))

    def summary(self) -> dict[str, Any]:
        self.stop.set()
        self.thread.join()
        peak = {r: max(kb for _, kb in s) / 1024 for r, s in self.samples.items()}
        agents = [v for r, v in peak.items() if r.startswith(("agent-", "host-"))]
        out: dict[str, Any] = {"peak_mb": peak}
        if agents:
            out["agent_process_peak_mb"] = max(agents)
        rec = self.samples.get("recorder", [])
        if len(rec) >= 8:  # flat or growing: the last quarter against the second quarter
            q = len(rec) // 4
            out["recorder_mb_q2"] = sorted(kb for _, kb in rec[q : 2 * q])[q // 2] / 1024
            out["recorder_mb_q4"] = sorted(kb for _, kb in rec[3 * q :])[q // 2] / 1024
        return out


def tether_run(spec: dict[str, Any]) -> dict[str, Any]:
    """`tether run` as a user runs it; ticks/s of the world's clock, start-up and memory."""
    with tempfile.TemporaryDirectory() as tmp:
        # JSON: a 10,000-agent scenario takes ~0.6 s to read as JSON, ~4 s as YAML.
        path = Path(tmp) / "scenario.json"
        path.write_text(json.dumps(scenario_doc(spec)))
        argv = [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                str(Path(tmp) / "run"), "-q"]
        if spec["mode"] == "inprocess":
            argv.append("--inprocess")
        else:
            argv += ["--agents-per-process", str(spec.get("per_process", 1)),
                     "--wire", spec.get("wire", "per-agent")]
        if not spec.get("recorder", False):
            argv.append("--no-recorder")
        # (the agent processes import bench/talk.py for the "messages" rows)
        env = os.environ | {"PYTHONPATH": os.pathsep.join(
            p for p in (str(HERE), os.environ.get("PYTHONPATH", "")) if p)}
        process = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True, env=env)
        sampler = RssSampler(process.pid)
        _, err = process.communicate(timeout=1800)
        memory = sampler.summary()
        if process.returncode != 0:
            raise RuntimeError(f"tether run failed ({process.returncode}): {err[-2000:]}")
        metrics = json.loads((Path(tmp) / "run" / "metrics.json").read_text())
        if spec["mode"] == "distributed":
            memory["equal_to_inprocess"] = same_as_inprocess(Path(tmp) / "run", spec)
    if spec["mode"] == "inprocess":
        memory["peak_mb"] = {"inprocess": _peak_of_child()}
    return {"rate": metrics["ticks_per_s"], "ticks": metrics["ticks"],
            "startup_s": metrics.get("startup_s"), "missed": metrics.get("missed_deadlines"),
            "connected": metrics.get("connected_throughout"), **memory}


def same_as_inprocess(run: Path, spec: dict[str, Any]) -> bool:
    """Whether the run's trajectory equals the in-process run's, bit for bit."""
    import numpy as np

    from tether_orchestrator.inprocess import run_inprocess
    from tether_schemas.loading import parse_scenario

    reference = run_inprocess(parse_scenario(scenario_doc(spec)))[0].trajectory()
    got = np.load(run / "trajectory.npz")
    return all(got[k].shape == reference[k].shape and got[k].tobytes() == reference[k].tobytes()
               for k in ("t", "pose", "control", "phi"))


def _peak_of_child() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


def bare(spec: dict[str, Any]) -> dict[str, Any]:
    from bare import bare_rate
    from tether_schemas.loading import parse_scenario

    scenario = parse_scenario(scenario_doc(spec))
    rate = bare_rate(scenario, spec.get("per_process", 1), spec.get("wire", "per-agent"),
                     spec.get("recorder", False), scenario.time.ticks)
    return {"rate": rate}


def sensing(spec: dict[str, Any]) -> dict[str, Any]:
    """World sensing per tick (neighbour pairs and every reading), by k-d tree and, up to
    ``dense_max``, by all pairs; best of ``repeat``."""
    import numpy as np

    from tether_core import sensing as s
    from tether_schemas.loading import parse_scenario
    from tether_world.simulation import Simulation

    sim = Simulation(parse_scenario(scenario_doc(spec)))
    pose = sim.pose

    def best(dense: bool) -> float:
        saved = s.DENSE_MAX
        s.DENSE_MAX = 10**9 if dense else 0
        try:
            times = []
            for _ in range(spec.get("repeat", 5)):
                t0 = time.perf_counter()
                pairs = sim.sensor.neighbor_pairs(np.ascontiguousarray(pose[:, :2]))
                sim.sensor.read_batch(0, 0.0, pose, pairs)
                times.append(time.perf_counter() - t0)
            return min(times) * 1e3
        finally:
            s.DENSE_MAX = saved

    out = {"tree_ms": best(False), "lists_ms": _kept_lists_ms(spec)}
    if spec["n"] <= spec.get("dense_max", 3000):
        out["all_pairs_ms"] = best(True)
    return out


def _kept_lists_ms(spec: dict[str, Any]) -> float:
    """The same per state of a run (the formation law moving the agents), as the world
    does it: kept neighbour lists, searched again when the agents have moved (the
    integration included, ~2% of it)."""
    import numpy as np

    from tether_agent.team import Team
    from tether_schemas.loading import parse_scenario
    from tether_world.simulation import Simulation

    sim = Simulation(parse_scenario(scenario_doc(spec)))
    team = Team(sim.scenario, range(sim.n))
    spent, ticks = 0.0, sim.ticks
    for _ in range(ticks):
        commands = team.answer(sim.read_batch()).commands
        if isinstance(commands, dict):  # a small team, answered agent by agent
            commands = (np.array([commands[k].control for k in range(sim.n)]),
                        np.array([commands[k].phi for k in range(sim.n)]))
        t0 = time.perf_counter()
        sim.advance(*commands)
        sim.read_batch()
        spent += time.perf_counter() - t0
    return spent / ticks * 1e3


def env_rate(spec: dict[str, Any]) -> dict[str, Any]:
    """Issue 23: steps/s of tether.envs.parallel_env over the whole scenario (reset not
    counted). ``actions: law`` (the default): every step's actions are the controls of the
    in-process run of the same scenario, so the world does the same work as in that run
    and the difference is the environment's own (observations, rewards, the dicts); with
    ``policy`` a NumPy MLP (43-32-2) also runs on the observations each step (its output
    not applied); ``actions: random``: a random action of its space for every agent, a
    trajectory on which every agent moves every tick."""
    import numpy as np

    import tether.envs as te
    from tether_orchestrator.inprocess import run_inprocess
    from tether_schemas.loading import parse_scenario

    doc = scenario_doc(spec)
    env = te.parallel_env(doc, terminate_on=())
    obs, _ = env.reset()
    ids = env.possible_agents
    sizes = [env.encoder.size, 32, 2]
    mlp = te.MLP.from_flat(np.random.default_rng(0).normal(0.0, 0.3, te.n_params(sizes)),
                           sizes)
    if spec.get("actions", "law") == "random":
        space = env.action_space(ids[0])
        space.seed(0)
        actions = np.stack([[space.sample() for _ in ids] for _ in range(env.sim.ticks)])
    else:
        actions = run_inprocess(parse_scenario(doc))[0].trajectory()["control"]
    steps = 0
    started = time.perf_counter()
    while env.agents:
        if spec.get("policy"):
            mlp.act(np.stack([obs[a] for a in ids]))
        obs, *_ = env.step(dict(zip(ids, actions[steps], strict=True)))
        steps += 1
    wall = time.perf_counter() - started
    return {"rate": steps / wall, "agent_steps_per_s": steps * len(ids) / wall,
            "ticks": steps, "agents": len(ids)}


def peer(spec: dict[str, Any]) -> dict[str, Any]:
    """Issue 25: a co-simulation peer's bare loop (bench/peers.py) with the scenario's
    agents, ticks and per-agent message sizes."""
    from bare import agent_message_sizes
    from peers import peer_rate
    from tether_schemas.loading import parse_scenario

    scenario = parse_scenario(scenario_doc(spec))
    sensor, command = agent_message_sizes(scenario)
    rate = peer_rate(spec["peer"], len(scenario.agent_ids), scenario.time.ticks, sensor,
                     command, core=spec.get("core", "ipc"))
    return {"rate": rate, "agents": len(scenario.agent_ids), "ticks": scenario.time.ticks,
            "sensor_bytes": sensor, "command_bytes": command}


KINDS = {"run": tether_run, "bare": bare, "sensing": sensing, "env": env_rate, "peer": peer}


USAGE = ("usage: python bench/measure.py SPEC: one measurement of bench/suite.py's plan, "
         "SPEC its JSON, e.g. '{\"kind\": \"run\", \"mode\": \"inprocess\", \"task\": "
         "\"formation\", \"n\": 100}'; kinds: " + ", ".join(KINDS))


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] in ("-h", "--help"):
        print(USAGE, file=sys.stderr)
        sys.exit(2)
    request = json.loads(sys.argv[1])
    print(json.dumps(KINDS[request["kind"]](request)))
