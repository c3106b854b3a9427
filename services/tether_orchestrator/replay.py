"""`tether replay DIR --agent ID`: feed what an agent's sensor read in a recorded run to
its controller (or another one) and compare the commands with the recorded ones, bit
for bit.

The readings are rebuilt from the recorded states (trajectory.npz's ``pose[k]``) with
the world's own code: the sensor model of :class:`tether_world.simulation.Simulation`
and the run's :class:`tether_world.faults.FaultPlan`, replayed from tick 0 in order
(its drops and noise are drawn from the scenario's seed once per tick, the noise over
every agent's reading in agent order, and delays come from its own history; so every
tick's readings of *all* agents go through it, whichever agents are replayed). The
controllers are built and called by :class:`tether_agent.team.Team`, as in a run, so a
controller that raises or answers nonsense fails a tick the same way.

A controller may keep memory (the rendezvous law's d(theta_d)/dt), so it always sees
every reading of its agent from tick 0, as in the run; ``--from K`` only says where the
comparison starts. Ticks on which the agent got no reading are not stepped; ticks whose
command was lost (a fault, a late or dead agent) are stepped but not compared, since
the recorded command there is the miss policy's. A tick whose recorded command is
missing because the controller failed (``command_lost`` with cause
``controller_error`` or ``invalid_command``) is compared: the replayed controller must
fail it too.

Lives here, above both tether_world and tether_agent (docs/architecture.md's layers:
neither of them may import the other), like the in-process runner.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_agent.registry import Choice, choices
from tether_agent.team import CONTROLLER_ERROR, INVALID_COMMAND, Team
from tether_core.controllers import Command
from tether_core.errors import ReplayError, RunDirectoryError, ScenarioError, TetherError
from tether_core.reading import BatchReading, SensorReading
from tether_schemas.loading import parse_scenario
from tether_world.faults import FaultPlan, TickFaults
from tether_world.messagelog import read_messages
from tether_world.network import Mail
from tether_world.runread import read_run
from tether_world.simulation import sensor_model

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

EXIT_SAME, EXIT_DIFFERENT, EXIT_BAD_INPUT = 0, 1, 2
# Why a recorded command is not compared: the run's faults, or the miss policy's events.
FAILED_CAUSES = (CONTROLLER_ERROR, INVALID_COMMAND)
SKIP_WORDS = {"no_reading": "no reading", "command_lost": "command lost",
              "deadline": "deadline missed", "agent_dead": "agent dead",
              "unrecorded": "filled by the miss policy without an event"}


# -- the run directory ----------------------------------------------------------------


@dataclass
class RecordedRun:
    """What a run directory recorded: its scenario, states and commands, and for each
    (tick, agent index) whose command the miss policy filled, the event's cause."""

    path: Path
    scenario: Scenario
    pose: np.ndarray  # (T, N, 3)
    control: np.ndarray  # (T-1, N, 2)
    phi: np.ndarray  # (T-1, N)
    misses: dict[tuple[int, int], str]
    restarts: dict[int, list[int]]  # agent index -> ticks its process was restarted at
    made: str  # how the run was made, from metrics.json ("" if unknown)
    external: frozenset[str] = frozenset()  # outside agents (tether run --external)
    state: np.ndarray | None = None  # (T, N, S): the pose and the plants' own state

    @property
    def states(self) -> np.ndarray:
        """(T, N, S): the whole recorded state (the pose, for the paper's plants)."""
        return self.pose if self.state is None else self.state

    @property
    def ticks(self) -> int:
        """Ticks with recorded commands: 0 .. ticks - 1."""
        return len(self.control)


def load_run(path: Path) -> RecordedRun:
    """DIR's scenario, states (trajectory.npz, or the tick log of a run still going or
    crashed: tether_world.runread) and events; RunDirectoryError when DIR is not a run
    directory, ReplayError when its states cannot be replayed."""
    run = read_run(path, tick_log=True)
    scenario = run.scenario
    if np.asarray(run.pose[0], dtype=np.float64).tobytes() != scenario.starts_array().tobytes():
        raise ReplayError(f"{path}: the recorded states do not start where scenario.json's "
                          "agents start: the two files are not of the same run.")
    if len(run.control) == 0:
        raise ReplayError(f"{path}: the run stopped before its first command; nothing to "
                          "replay.")
    misses, restarts = _read_events(run.events(), {a: k for k, a in enumerate(run.agent_ids)})
    made, external = _how_made(run.metrics)
    return RecordedRun(path, scenario, run.pose, run.control, run.phi, misses, restarts, made,
                       external, run.state)


def _read_events(events: Iterable[dict[str, Any]], index: dict[str, int],
                 ) -> tuple[dict[tuple[int, int], str], dict[int, list[int]]]:
    """The miss policy's events (deadline_missed, command_lost) by (tick, agent), and the
    ticks at which agents' processes were restarted."""
    misses: dict[tuple[int, int], str] = {}
    restarts: dict[int, list[int]] = {}
    for event in events:
        kind = event.get("kind")
        if kind in ("deadline_missed", "command_lost") and event.get("agent") in index:
            misses[(int(event["tick"]), index[event["agent"]])] = str(event.get("cause"))
        elif kind == "agent_restarted":
            for a in event.get("agents", ()):
                if a in index:
                    restarts.setdefault(index[a], []).append(int(event["tick"]))
    return misses, restarts


def _how_made(metrics: dict[str, Any]) -> tuple[str, frozenset[str]]:
    """How metrics.json says the run was made, and its outside agents."""
    external = frozenset(str(a) for a in metrics.get("external_agents") or ())
    mode = metrics.get("mode")
    if mode == "distributed":
        return f"distributed, {metrics.get('wire') or 'per-agent'} wire", external
    return str(mode or ""), external


# -- the world's readings, rebuilt ------------------------------------------------------


class SensorReplay:
    """What every agent's sensor gave it at each tick, from the recorded states: the
    world's sensor model and fault plan. Call :meth:`at` for every tick from 0, in order
    (the fault plan's draws and delays depend on it)."""

    def __init__(self, scenario: Scenario) -> None:
        # The world's own sensor model, built as the world builds it.
        self.sensor = sensor_model(scenario)
        self.own_names = scenario.state_names[3:]
        self.plan = FaultPlan(scenario)
        self.agent_ids = scenario.agent_ids
        self.dt = scenario.time.dt
        self.next = 0

    def at(self, tick: int, state: np.ndarray,
           agents: list[int]) -> tuple[TickFaults, dict[int, SensorReading]]:
        """Tick ``tick``'s faults, and the readings ``agents`` got of state ``state``
        (N, S: the pose, then the plants' own state if any; those of agents in
        ``faults.no_reading`` are there, but were never delivered)."""
        if tick != self.next:
            raise ValueError(f"the fault plan must see every tick in order: {tick} after "
                             f"{self.next - 1}")
        self.next += 1
        faults = self.plan.at(tick)
        batch = self.sensor.read_batch(tick, tick * self.dt,
                                       np.ascontiguousarray(state[:, :3]))
        if state.shape[1] > 3:  # the odometers, as the world reads them
            batch = batch.with_own(self.own_names, state[:, 3:])
        readings = self.plan.of_state(batch, self.agent_ids, faults)  # as the world does
        if isinstance(readings, BatchReading):  # only ours converted
            return faults, {k: readings.rows(k, k + 1).readings(self.agent_ids)[0]
                            for k in agents}
        return faults, {k: readings[k] for k in agents}


# -- replaying and comparing ------------------------------------------------------------

Answer = Command | str  # a command, or the reason the agent answered without one


@dataclass
class Difference:
    tick: int
    t: float
    recorded: Answer
    replayed: Answer


@dataclass
class AgentReport:
    """One agent's replay over ticks ``first..last``."""

    agent: str
    controller: str
    compared: int = 0
    differing: int = 0
    first: Difference | None = None
    max_control: tuple[float, int] = (0.0, -1)  # largest |difference|, and its tick
    max_phi: tuple[float, int] = (0.0, -1)
    skipped: Counter[str] = field(default_factory=Counter)
    plan_disagrees: list[int] = field(default_factory=list)  # ticks: faults vs events
    restarts: list[int] = field(default_factory=list)
    outside: bool = False  # an outside agent of the run: its commands came from elsewhere

    @property
    def identical(self) -> bool:
        return self.differing == 0

    def note(self, tick: int, t: float, recorded: Answer, replayed: Answer) -> None:
        self.compared += 1
        if isinstance(recorded, Command) and isinstance(replayed, Command):
            mine = np.array([*replayed.control, replayed.phi], dtype=np.float64)
            theirs = np.array([*recorded.control, recorded.phi], dtype=np.float64)
            if mine.tobytes() == theirs.tobytes() and replayed.message == recorded.message:
                return
            gap = np.abs(mine - theirs)
            if gap[:2].max() > self.max_control[0]:
                self.max_control = (float(gap[:2].max()), tick)
            if gap[2] > self.max_phi[0]:
                self.max_phi = (float(gap[2]), tick)
        elif recorded == replayed:  # both failed, for the same reason
            return
        self.differing += 1
        if self.first is None:
            self.first = Difference(tick, t, recorded, replayed)


def replay(run: RecordedRun, agents: list[int], chosen: list[Choice], first: int = 0,
           last: int | None = None) -> list[AgentReport]:
    """Replay ``agents`` (scenario indices) of ``run`` with the controllers ``chosen`` (one
    per agent of the scenario), from tick 0, comparing ticks ``first..last``."""
    last = run.ticks - 1 if last is None else last
    scenario = run.scenario
    ids = scenario.agent_ids
    sensors = SensorReplay(scenario)
    team = Team(scenario, agents, chosen)
    reports = {k: AgentReport(ids[k], _describe(chosen[k]), restarts=run.restarts.get(k, []),
                              outside=ids[k] in run.external) for k in agents}
    messages = read_messages(run.path)  # what each agent sent, and what reached whom
    for tick in range(last + 1):
        faults, readings = sensors.at(tick, run.states[tick], agents)
        readings = with_recorded_mail(readings, messages.mail(tick), ids)
        t = tick * sensors.dt
        for k in agents:
            report = reports[k]
            lost = (k in faults.no_reading) or (k in faults.command_lost)
            cause = run.misses.get((tick, k))
            if lost != (cause in ("no_reading", "command_lost")) and tick >= first:
                report.plan_disagrees.append(tick)
            if k in faults.no_reading:  # never delivered: the controller was not called
                if tick >= first:
                    report.skipped["no_reading"] += 1
                continue
            got = team.answer_one(k, readings[k])  # stepped even if its command is lost
            replayed: Answer = got if isinstance(got, Command) else got[0]
            if tick < first:
                continue
            if k in faults.command_lost:
                report.skipped["command_lost"] += 1
                continue
            if cause in FAILED_CAUSES:
                report.note(tick, t, cause, replayed)
            elif cause is not None:
                report.skipped[cause] += 1
            elif math.isnan(run.phi[tick, k]):  # no real command has a NaN phi
                report.skipped["unrecorded"] += 1
            else:
                c = run.control[tick, k]
                recorded = Command(tick, (float(c[0]), float(c[1])), float(run.phi[tick, k]),
                                   messages.sent.get(tick, {}).get(k))
                report.note(tick, t, recorded, replayed)
    return [reports[k] for k in agents]


def with_recorded_mail(readings: dict[int, SensorReading], mail: Mail,
                       ids: tuple[str, ...]) -> dict[int, SensorReading]:
    """The replayed agents' readings with the messages the run delivered to them."""
    if not len(mail):
        return readings
    out = dict(readings)
    for k, reading in readings.items():
        at = [m for m, r in enumerate(mail.recipient.tolist()) if r == k]
        if at:
            out[k] = dataclasses.replace(reading, messages={
                ids[int(mail.sender[m])]: mail.payloads[m] for m in at})
    return out


def _describe(choice: Choice) -> str:
    params = choice.params.model_dump(exclude_unset=True, mode="json")
    return choice.use + (f" {json.dumps(params, sort_keys=True)}" if params else "")


# -- choosing the controllers -----------------------------------------------------------


def choose(run: RecordedRun, agents: list[int], use: str | None,
           params: dict[str, Any] | None) -> list[Choice]:
    """Every agent's controller as recorded in scenario.json, or for ``agents`` the one
    ``use`` names with ``params`` (``use`` None: the recorded one with new params),
    validated as a scenario's are; problems name --use and --params."""
    source = str(run.path / "scenario.json")
    try:
        recorded = choices(run.scenario, source)
    except ScenarioError as exc:
        if use is None:
            raise ReplayError([*exc.lines(), "(its controllers must be importable here; "
                               "or name another with --use)"]) from None
        recorded = []
    if use is None and params is None:
        return recorded
    doc = json.loads((run.path / "scenario.json").read_text(encoding="utf-8"))
    for k in agents:
        name = use if use is not None else recorded[k].use
        doc["agents"][k]["controller"] = {"use": name, "params": params or {}}
    try:
        return choices(parse_scenario(doc, source), source)
    except ScenarioError as exc:
        raise ReplayError(_flag_problems(exc, agents, use)) from None


def _flag_problems(exc: ScenarioError, agents: list[int], use: str | None) -> list[str]:
    """The scenario's problems with our agents' controller paths turned into the flags."""
    out: list[str] = []
    for problem in exc.problems:
        line = f"{exc.source}: {problem}"
        for k in agents:
            head = f"agents[{k}]"
            if problem.path.startswith(f"{head}.controller.params"):
                rest = problem.path[len(f"{head}.controller.params"):].lstrip(".")
                line = f"--params: {rest + ': ' if rest else ''}{problem.message}"
            elif problem.path.startswith(f"{head}.controller") or problem.path == (
                    f"{head}.dynamics"):
                line = f"--use {use}: {problem.message}" if use else f"--params: {problem}"
            else:
                continue
            break
        if line not in out:
            out.append(line)
    return out


# -- the command line -------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Rebuild what an agent's sensor read at every tick of a recorded run (the world's "
        "sensor model on the recorded states, with the run's noise and faults from its "
        "seed), feed it to the agent's controller as recorded (or --use another), and "
        "compare the commands with the recorded ones bit for bit. The controller always "
        "sees every reading from tick 0 (it may keep memory); --from/--to choose the ticks "
        "compared. Exit 0 identical, 1 different, 2 bad input. docs/debugging.md.")
    parser.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory")
    parser.add_argument("--agent", required=True, metavar="ID[,ID...]",
                        help="the agent to replay; several, comma-separated, or 'all'")
    parser.add_argument("--use", default=None, metavar="CONTROLLER",
                        help="replay this controller instead of the recorded one: a "
                             "registered name (tether controllers) or package.module:Class")
    parser.add_argument("--params", default=None, metavar="JSON",
                        help="its parameters as a JSON object (without --use: the recorded "
                             "controller's, replaced)")
    parser.add_argument("--from", dest="first", type=int, default=None, metavar="K",
                        help="first tick to compare (default 0)")
    parser.add_argument("--to", dest="last", type=int, default=None, metavar="K",
                        help="last tick to compare, inclusive (default: the run's last "
                             "command)")


def main(args: argparse.Namespace) -> int:
    try:
        run = load_run(args.run_dir)
        agents = _agents(args.agent, run)
        first, last = _range(args.first, args.last, run)
        params = _params(args.params)
        chosen = choose(run, agents, args.use, params)
        started = time.perf_counter()
        reports = replay(run, agents, chosen, first, last)
        wall = time.perf_counter() - started
    except (ReplayError, RunDirectoryError) as exc:
        for line in exc.lines():
            print(f"tether replay: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except TetherError as exc:  # a controller that cannot be built (its constructor raised)
        flag = f"--use {args.use}: " if args.use else ""
        print(f"tether replay: {flag}{exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(_header(run, first, last, wall))
    for report in reports:
        print(_format(report))
    differ = [r.agent for r in reports if not r.identical]
    if len(reports) > 1:
        print(f"{len(reports) - len(differ)} of {len(reports)} agents identical"
              + (f"; different: {', '.join(differ)}" if differ else ""))
    return EXIT_DIFFERENT if differ else EXIT_SAME


def _agents(text: str, run: RecordedRun) -> list[int]:
    ids = run.scenario.agent_ids
    if text == "all":
        return list(range(len(ids)))
    index = {a: k for k, a in enumerate(ids)}
    wanted = [a.strip() for a in text.split(",") if a.strip()]
    unknown = [a for a in wanted if a not in index]
    if unknown or not wanted:
        shown = ", ".join(ids[:12]) + (", ..." if len(ids) > 12 else "")
        raise ReplayError(f"--agent {text}: no agent {', '.join(unknown) or '(none given)'} "
                          f"in {run.path} (its agents: {shown}).")
    return sorted({index[a] for a in wanted})


def _range(first: int | None, last: int | None, run: RecordedRun) -> tuple[int, int]:
    top = run.ticks - 1
    span = f"the run's commands are ticks 0-{top}"
    lo = 0 if first is None else first
    hi = top if last is None else last
    if not 0 <= lo <= top:
        raise ReplayError(f"--from {lo}: {span}.")
    if not 0 <= hi <= top:
        raise ReplayError(f"--to {hi}: {span}.")
    if lo > hi:
        raise ReplayError(f"--from {lo} --to {hi}: the range is empty (from > to).")
    return lo, hi


def _params(text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    try:
        params = json.loads(text)
    except ValueError as exc:
        raise ReplayError(f"--params: not JSON ({exc}).") from None
    if not isinstance(params, dict):
        raise ReplayError(f"--params: expected a JSON object, got {type(params).__name__}.")
    return params


def _header(run: RecordedRun, first: int, last: int, wall: float) -> str:
    s = run.scenario
    made = f", {run.made}" if run.made else ""
    noise = s.noise.range_std or s.noise.bearing_std
    world = [f"seed {s.seed}"] + (["noise"] if noise else []) + (
        [f"{len(s.faults)} faults"] if s.faults else [])
    return (f"{run.path} ({s.name}{made}; {', '.join(world)}): ticks {first}-{last} compared, "
            f"{last + 1} replayed in {wall:.2f} s ({(last + 1) / max(wall, 1e-9):.0f} "
            "ticks/s)")


def _format(r: AgentReport) -> str:
    skipped = sum(r.skipped.values())
    why = ", ".join(f"{n} {SKIP_WORDS.get(c, c)}" for c, n in sorted(r.skipped.items()))
    lines = [f"{r.agent} ({r.controller}): {r.compared} ticks compared, "
             + ("identical" if r.identical else f"{r.differing} differ")
             + (f"; {skipped} skipped ({why})" if skipped else "; none skipped")]
    if r.first is not None:
        d = r.first
        lines += [f"  first difference at tick {d.tick} (t = {d.t:g} s):",
                  f"    recorded: {_answer(d.recorded)}",
                  f"    replayed: {_answer(d.replayed)}"]
        parts = [f"control {value:.6g} at tick {tick}" for value, tick in (r.max_control,)
                 if tick >= 0]
        parts += [f"phi {value:.6g} at tick {tick}" for value, tick in (r.max_phi,)
                  if tick >= 0]
        lines.append(f"  largest difference: {', '.join(parts)}" if parts else
                     "  largest difference: 0 (only the sign of a zero differs, or only "
                     "whether a command came)")
    if r.plan_disagrees:
        lines.append(f"  warning: the faults rebuilt from the seed and events.jsonl disagree "
                     f"on {len(r.plan_disagrees)} ticks (first: {r.plan_disagrees[0]}): the "
                     "run was not made by this version's fault plan")
    if r.outside:
        lines.append("  note: an outside agent of this run (tether run --external): its "
                     "recorded commands came from outside Tether")
    if r.restarts:
        lines.append(f"  note: its process was restarted at tick(s) "
                     f"{', '.join(map(str, r.restarts))}; the recorded controller started "
                     "again without memory there, the replayed one keeps its memory")
    return "\n".join(lines)


def _answer(a: Answer) -> str:
    if isinstance(a, str):
        return f"no command ({a})"
    text = f"control ({a.control[0]!r}, {a.control[1]!r}), phi {a.phi!r}"
    if a.message is not None:
        from tether_bus.codec import unpack_message

        text += f", message {unpack_message(a.message)!r}"
    return text
