"""Outside agents (`tether run --external IDS --run RUN`, docs/agents.md): an agent that
Tether does not start, written with zenoh and msgpack alone (examples/outside_agent.py),
joins a run and is answered like the others; the start-up timeout names one that never
comes; the flags it cannot go with exit 2 before anything starts."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from proctools import wait_until
from runkit import ROOT, tether
from scenkit import paper
from tether_bus import keys
from tether_core.errors import RunIdInUse
from tether_orchestrator.runid import claim_run_id

EXAMPLE = ROOT / "examples" / "outside_agent.py"
GAIN = 0.5  # the example's default k


def run_id() -> str:
    """A run id of its own per test: no two tests' keys meet."""
    return f"outside-{uuid.uuid4().hex[:8]}"


def law(neighbor_rel: list[list[float]], gain: float = GAIN) -> list[float]:
    """docs/agents.md's law, written again here: u = k * mean(p_j - p_i), 0 without any."""
    if not neighbor_rel:
        return [0.0, 0.0]
    n = len(neighbor_rel)
    return [gain * (sum(r[0] for r in neighbor_rel) / n),
            gain * (sum(r[1] for r in neighbor_rel) / n)]


def scenario_file(tmp_path: Path, doc: dict[str, Any]) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


class Processes:
    """Subprocesses of one test, their stderr in files; each killed at the end if alive."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.started: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        with (self.tmp / f"{name}.out").open("wb") as out, \
                (self.tmp / f"{name}.err").open("wb") as err:
            p = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                 cwd=ROOT)
        self.started[name] = p
        return p

    def err(self, name: str) -> str:
        return (self.tmp / f"{name}.err").read_text(errors="replace")

    def out(self, name: str) -> str:
        return (self.tmp / f"{name}.out").read_text(errors="replace")

    def close(self) -> None:
        for p in self.started.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    p = Processes(tmp_path)
    try:
        yield p
    finally:
        p.close()


def tether_run(procs: Processes, path: Path, out: Path, *flags: str) -> subprocess.Popen[bytes]:
    return procs.start("run", [sys.executable, "-m", "tether_cli.main", "run", str(path),
                               "--out", str(out), "-q", "--no-recorder", *flags])


def printed(text: str, item: str) -> list[str]:
    """The values of the lines ``ITEM: VALUE`` the orchestrator printed for outside agents."""
    head = f"{item}: "
    return [line[len(head):] for line in text.splitlines() if line.startswith(head)]


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
def test_an_outside_agent_joins_the_run_and_its_answers_are_applied(
        tmp_path: Path, procs: Processes) -> None:
    doc = paper("uf_formation", 3.0)
    ident, run = "u0", run_id()
    out = tmp_path / "run"
    # Hosts of 5 of the 19 agents Tether starts: u1-u5 (u0 is not among them), u6-u10, ...
    orchestrator = tether_run(procs, scenario_file(tmp_path, doc), out, "--external", ident,
                              "--run", run, "--agents-per-process", "5",
                              "--startup-timeout", "60")
    wait_until(lambda: printed(procs.err("run"), "events key (the run ends with the world's "
                                                 "run_stop)")
               or orchestrator.poll() is not None, 60, "the orchestrator to say where to join")
    said = procs.err("run")
    assert orchestrator.poll() is None, said
    # What an outside agent needs, printed even with -q, one item a line; keys as keys.py has them.
    assert printed(said, "run id") == [run]
    endpoint, = printed(said, "endpoint")
    assert endpoint.startswith("tcp/127.0.0.1:")
    assert printed(said, f"agent {ident} sensor key (subscribe)") == [keys.sensor(run, ident)]
    assert printed(said, f"agent {ident} command key (publish)") == [keys.command(run, ident)]
    assert printed(said, f"agent {ident} liveliness token (declare last)") == [
        keys.alive(run, "agent", ident)]
    assert "docs/agents.md" in said

    log = tmp_path / "answers.jsonl"
    agent = procs.start("agent", [sys.executable, str(EXAMPLE), "--run", run, "--id", ident,
                                  "-e", endpoint, "--log", str(log)])
    assert orchestrator.wait(180) == 0, procs.err("run")
    assert agent.wait(30) == 0, procs.out("agent") + procs.err("agent")  # by itself, on run_stop

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["missed_deadlines"] == 0
    assert metrics["commands_dropped"] == 0
    assert metrics["external_agents"] == [ident]
    assert metrics["agent_processes"] == 4  # 19 agents in hosts of 5; none for u0
    rest = [a["id"] for a in doc["agents"] if a["id"] != ident]
    hosts = [f"host-{rest[k]}-{rest[min(k + 5, len(rest)) - 1]}" for k in range(0, 19, 5)]
    assert sorted(p.stem for p in (out / "logs").iterdir()) == sorted([*hosts, "world"])
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert next(e for e in events if e["kind"] == "run_start")["run_id"] == run

    # Every tick answered once, with the example's law of the reading it got, and the world
    # applied exactly that (msgpack doubles cross unchanged both ways).
    traj = np.load(out / "trajectory.npz")
    ids = list(traj["agent_ids"])
    i = ids.index(ident)
    answers = [json.loads(x) for x in log.read_text().splitlines()]
    ticks = traj["control"].shape[0]
    assert [a["tick"] for a in answers] == list(range(ticks))
    sent = np.array([a["answer"]["control"] for a in answers], dtype=np.float64)
    want = np.array([law(a["neighbor_rel"]) for a in answers], dtype=np.float64)
    assert want.tobytes() == sent.tobytes()
    assert traj["control"][:, i].tobytes() == sent.tobytes()
    assert any(a["neighbor_rel"] for a in answers)  # it did see neighbours (not all zeros)
    # ... and its readings were the world's own: p_j - p_i of the recorded poses.
    for a in answers:
        pose = traj["pose"][a["tick"], :, :2]
        rel = [(pose[ids.index(j)] - pose[i]).tolist() for j in a["neighbor_ids"]]
        assert rel == a["neighbor_rel"], a["tick"]


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
def test_an_outside_agent_that_never_joins_fails_the_run_at_the_startup_timeout(
        tmp_path: Path, procs: Processes) -> None:
    out = tmp_path / "run"
    started = time.monotonic()
    orchestrator = tether_run(procs, scenario_file(tmp_path, paper("uf_formation", 1.0)), out,
                              "--external", "u3", "--run", run_id(),
                              "--agents-per-process", "10", "--startup-timeout", "3")
    code = orchestrator.wait(60)
    took = time.monotonic() - started
    said = procs.err("run")
    assert code == 1, said
    assert "outside agent(s) u3 never joined within 3 s" in said
    assert "Traceback" not in said
    assert took < 30, f"took {took:.1f} s to give up after a 3 s start-up timeout"
    assert printed(said, "agent u3 sensor key (subscribe)")  # it said what u3 needed
    # (no_orphans: every process of the run has gone)


@pytest.mark.parametrize(("flags", "fault", "said"), [
    (["--external", "zz,u0"], None, ["--external: zz not an agent", "u0, u1, u2"]),
    (["--external", ","], None, ["--external: expected agent ids"]),
    (["--external", "u0", "--inprocess"], None, ["--external", "in-process"]),
    (["--external", "u0", "--wire", "per-host", "--agents-per-process", "5"], None,
     ["--external", "per-agent wire"]),
    (["--external", "u0", "--secure"], None, ["--secure", "credentials"]),
    (["--external", "u0", "--attach", "--run", "x"], None, ["--external", "--attach"]),
    (["--external", "u0"], {"kind": "kill_agent", "agent": "u0", "at": 0.5},
     ["faults[0].agent", "kill_agent", "cannot signal a process it did not start"]),
    (["--external", "u1,u0"], {"kind": "stall_agent", "agent": "u0", "at": 0.5,
                               "duration": 0.2}, ["faults[0].agent", "stall_agent"]),
    (["--run", "a/b"], None, ["--run", "one key chunk", "'a/b'"]),
    (["--run", "x*"], None, ["--run", "one key chunk"]),
    (["--run", "x", "--inprocess"], None, ["--run", "in-process"]),
], ids=["unknown-id", "no-id", "inprocess", "per-host", "secure", "attach", "kill-fault",
        "stall-fault", "run-slash", "run-wildcard", "run-inprocess"])
def test_flags_outside_agents_cannot_go_with_exit_2_before_anything_starts(
        tmp_path: Path, flags: list[str], fault: dict[str, Any] | None,
        said: list[str]) -> None:
    doc = paper("uf_formation", 1.0)
    if fault is not None:
        doc["faults"] = [fault]
    out = tmp_path / "run"
    result = tether("run", str(scenario_file(tmp_path, doc)), "--out", str(out), *flags)
    assert result.returncode == 2, result.stderr
    for text in said:
        assert text in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists()  # no run directory, nothing started


def test_a_run_id_in_use_on_this_machine_is_refused(tmp_path: Path) -> None:
    run = run_id()
    with claim_run_id(run):  # as a run with --run RUN holds it while it goes
        result = tether("run", str(scenario_file(tmp_path, paper("uf_formation", 1.0))),
                        "--out", str(tmp_path / "run"), "--run", run)
        with pytest.raises(RunIdInUse), claim_run_id(run):
            pass
    assert result.returncode == 2, result.stderr
    assert f"--run {run}: another run on this machine has this run id" in result.stderr
    assert not (tmp_path / "run").exists()
    with claim_run_id(run):  # free again once its run ended
        pass
    with claim_run_id(run, tmp_path), pytest.raises(RunIdInUse), claim_run_id(run, tmp_path):
        pass


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
def test_an_outside_agent_sends_and_receives_neighbour_messages(
        tmp_path: Path, procs: Processes, monkeypatch: pytest.MonkeyPatch) -> None:
    from tether_bus.codec import unpack_message
    from tether_world.messagelog import read_messages

    monkeypatch.setenv("PYTHONPATH", str(ROOT / "tests"))  # the others: controllerkit.Chatter
    doc = paper("uf_formation", 2.0)
    doc["task"] = {"kind": "free", "controller": {"use": "controllerkit:Chatter"}}
    ident, run = "u0", run_id()
    out = tmp_path / "run"
    orchestrator = tether_run(procs, scenario_file(tmp_path, doc), out, "--external", ident,
                              "--run", run, "--agents-per-process", "10",
                              "--startup-timeout", "60")
    wait_until(lambda: printed(procs.err("run"), "endpoint")
               or orchestrator.poll() is not None, 60, "the orchestrator to say where to join")
    endpoint, = printed(procs.err("run"), "endpoint")
    log = tmp_path / "answers.jsonl"
    agent = procs.start("agent", [sys.executable, str(EXAMPLE), "--run", run, "--id", ident,
                                  "-e", endpoint, "--say", "--log", str(log)])
    assert orchestrator.wait(180) == 0, procs.err("run")
    assert agent.wait(30) == 0, procs.out("agent") + procs.err("agent")
    recorded = read_messages(out)
    answers = [json.loads(x) for x in log.read_text().splitlines()]
    assert all(recorded.sent[a["tick"]][0] is not None for a in answers)  # it sent each tick
    reached = [s for k in recorded.deliveries for s in recorded.deliveries[k][1]]
    assert reached.count(0) > 0  # ... and the others heard it
    for a in answers:  # what it heard is what the world delivered to it, decoded
        mail = recorded.mail(a["tick"])
        mine = {doc["agents"][s]["id"]: unpack_message(p)
                for r, s, p in zip(mail.recipient.tolist(), mail.sender.tolist(),
                                   mail.payloads, strict=True) if r == 0}
        assert a["messages"] == mine, a["tick"]
    assert any(a["messages"] for a in answers)
