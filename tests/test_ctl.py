"""`tether ctl`: an operator pauses, steps, re-rates and resumes a run through a router, the
world acknowledges each command, and the trajectory stays the in-process one bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import pytest
import yaml

from proctools import wait_until
from runkit import ROOT, assert_made_as_asked, assert_same_trajectory, tether
from scenkit import paper
from test_router import Router, client, router  # noqa: F401 (the fixture)
from test_security import ACL_TRACE
from tether_bus import keys
from tether_bus.config import open_session

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]


def events(out: Path) -> list[dict[str, Any]]:
    try:
        return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    except OSError:
        return []


def ctl(endpoint: str, run: str, *args: str, timeout: float = 10.0,
        ) -> subprocess.CompletedProcess[str]:
    return tether("ctl", run, *args, "-m", "client", "-e", endpoint, "--timeout", str(timeout))


def status(endpoint: str, run: str) -> tuple[str, int]:
    """(state, tick) from `tether ctl RUN status`."""
    done = ctl(endpoint, run, "status")
    assert done.returncode == 0, done.stderr
    words = done.stdout.splitlines()[0].split()  # run ID: STATE at tick K of N ...
    return words[2], int(words[5])


def test_pause_step_rate_and_resume_keep_the_trajectory(tmp_path: Path,
                                                        router: Router) -> None:  # noqa: F811
    # 300 ticks at real time: still running when a `tether ctl` started on a loaded machine
    # (seconds of interpreter start-up) comes; after `rate 0` the rest goes flat out.
    doc = paper("uf_formation", 30.0, realtime=1.0)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                            str(out), "-q", "--no-recorder", "-e", router.endpoint], cwd=ROOT,
                           stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: any(e["kind"] == "run_start" for e in events(out))
                   or run.poll() is not None, 60, "the run to start")
        run_id = next(e["run_id"] for e in events(out) if e["kind"] == "run_start")
        paused = ctl(router.endpoint, run_id, "pause")
        assert paused.returncode == 0 and "pausing at the next tick" in paused.stdout, paused
        wait_until(lambda: status(router.endpoint, run_id)[0] == "paused", 20, "the pause")
        _, held = status(router.endpoint, run_id)
        # Paused: a second later (10 ticks at real time) the clock has not moved.
        time.sleep(1.0)  # an observation window, not synchronisation
        assert status(router.endpoint, run_id) == ("paused", held)
        assert ctl(router.endpoint, run_id, "step", "5").returncode == 0
        wait_until(lambda: status(router.endpoint, run_id) == ("paused", held + 5), 20,
                   "5 ticks stepped, then the pause again")
        rated = ctl(router.endpoint, run_id, "rate", "0")
        assert rated.returncode == 0 and "rate 0" in rated.stdout
        assert ctl(router.endpoint, run_id, "resume").returncode == 0
        assert run.wait(timeout=60) == 0, run.stderr.read() if run.stderr else ""
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    kinds = [e["kind"] for e in events(out)]
    assert [k for k in kinds if k in ("paused", "stepped", "rate_changed", "resumed")] == [
        "paused", "stepped", "paused", "rate_changed", "resumed"]
    stepped = next(e for e in events(out) if e["kind"] == "stepped")
    assert stepped["tick"] == held and stepped["ticks"] == 5
    assert_made_as_asked(out, doc, "--no-recorder")
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missed_deadlines"] == 0 and metrics["status"] == "completed"


def ticks_per_s(arrivals: list[float]) -> float:
    """The tick rate of a run from the wall times its states arrived at."""
    assert len(arrivals) >= 8, f"only {len(arrivals)} states to measure a rate from"
    return (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])


@pytest.mark.slow
def test_rate_changes_the_measured_tick_rate_by_its_factor(tmp_path: Path,
                                                           router: Router) -> None:  # noqa: F811
    # Real time at dt 0.1 is 10 ticks/s; `rate 0.5` should make it 5. Slow rates: a loaded
    # machine keeps up with them, so the pacer alone sets the rate measured.
    doc = paper("unicycle_rendezvous", 60.0, agents=4, realtime=1.0)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    run_id = f"rate-{uuid.uuid4().hex[:8]}"
    arrivals: list[float] = []  # appended on zenoh's thread, one per state published
    with open_session(client(router.endpoint)) as session, session.declare_subscriber(
            keys.state(run_id), lambda _: arrivals.append(time.monotonic())):
        run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", str(path),
                                "--out", str(tmp_path / "run"), "--run", run_id, "-q",
                                "--no-recorder", "-e", router.endpoint], cwd=ROOT,
                               stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: len(arrivals) >= 25 or run.poll() is not None, 60,
                       "25 states of the run")
            before = ticks_per_s(arrivals[3:])  # the first few: agents still joining
            rated = ctl(router.endpoint, run_id, "rate", "0.5")
            assert rated.returncode == 0 and "rate 0.5" in rated.stdout, rated
            # The tick under way when the answer came is paced at the old rate: skip it.
            since = time.monotonic() + 0.25
            wait_until(lambda: sum(t > since for t in arrivals) >= 11 or run.poll() is not None,
                       30, "11 states at the new rate")
            after = ticks_per_s([t for t in arrivals if t > since])
            assert ctl(router.endpoint, run_id, "stop", "measured").returncode == 0
            assert run.wait(timeout=60) == 0, run.stderr.read() if run.stderr else ""
        finally:
            if run.poll() is None:
                run.kill()
                run.wait()
    assert 7.5 < before < 12.5, f"{before:.2f} ticks/s at real time (10 expected)"
    assert 0.375 < after / before < 0.625, (
        f"rate 0.5 took {before:.2f} ticks/s to {after:.2f} ({after / before:.2f}x)")


def test_ctl_of_a_run_that_does_not_exist_says_so_after_its_timeout(
        router: Router) -> None:  # noqa: F811
    started = time.monotonic()
    done = ctl(router.endpoint, "no-such-run-1234", "status", timeout=2.0)
    took = time.monotonic() - started
    assert done.returncode == 1
    assert "no world of run no-such-run-1234 was seen within 2 s" in done.stderr
    assert 2.0 <= took < 20.0  # the whole timeout (not 0.6 s), plus an interpreter's start


class PausedRun:
    """`tether run --paused` of four unicycles: alive, answering, until stopped."""

    def __init__(self, tmp: Path, *flags: str) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        path = tmp / "s.yaml"
        path.write_text(yaml.safe_dump(paper("unicycle_rendezvous", 5.0, agents=4)))
        self.out = tmp / "run"
        self.err = tmp / "run.err"
        with self.err.open("w") as err:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                 str(self.out), "-q", "--no-recorder", "--paused", *flags], cwd=ROOT,
                stderr=err, text=True)
        wait_until(lambda: "is paused at tick 0" in self.err.read_text()
                   or self.process.poll() is not None, 60, "the run to say how to reach it")
        line = next(x for x in self.err.read_text().splitlines() if "is paused" in x)
        self.run_id = line.split()[1]
        self.reach = line.split(" step 1 ", 1)[1].split()  # e.g. ["-e", "tcp/127.0.0.1:N"]

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


def test_ctl_answers_every_time_from_every_topology(
        tmp_path: Path, router: Router) -> None:  # noqa: F811
    """Fresh sessions, as each `tether ctl` opens one: through one router (peer and client),
    through a chain of two routers, and straight to the world's own port; 60 asks."""
    from tether_bus.config import ZenohOptions
    from tether_orchestrator.ctl import ask
    from tether_schemas.wire import CtlReply

    second = Router(tmp_path / "chain", connect=router.endpoint)
    behind = PausedRun(tmp_path / "behind", "-e", router.endpoint)
    direct = PausedRun(tmp_path / "direct")
    try:
        assert direct.reach[0] == "-e"
        topologies = {
            "peer via a router": (behind, ZenohOptions(connect=(router.endpoint,))),
            "client via a router": (behind, ZenohOptions(mode="client",
                                                         connect=(router.endpoint,))),
            "peer via two routers": (behind, ZenohOptions(connect=(second.endpoint,))),
            "client via two routers": (behind, ZenohOptions(mode="client",
                                                            connect=(second.endpoint,))),
            "peer to the world": (direct, ZenohOptions(connect=(direct.reach[1],))),
        }
        failures = []
        for name, (run, options) in topologies.items():
            for _ in range(12):
                reply = ask(options, run.run_id, {"kind": "ctl", "op": "status"}, 10.0)
                if not (isinstance(reply, CtlReply) and reply.state == "paused"):
                    failures.append((name, reply))
        assert not failures
        # The command itself, as printed by the run, answers too.
        shown = tether("ctl", direct.run_id, "status", *direct.reach)
        assert shown.returncode == 0 and "paused at tick 0" in shown.stdout, shown.stderr
        for run in (behind, direct):
            stopped = tether("ctl", run.run_id, "stop", *(["-e", router.endpoint]
                                                         if run is behind else run.reach))
            assert stopped.returncode == 0, stopped.stderr
            assert run.process.wait(timeout=60) == 0  # an operator's stop is no failure
    finally:
        behind.close()
        direct.close()
        second.stop()


def test_a_paused_run_waits_at_tick_0_and_steps_from_there(tmp_path: Path) -> None:
    run = PausedRun(tmp_path)
    try:
        assert status(run.reach[1], run.run_id) == ("paused", 0)
        assert ctl(run.reach[1], run.run_id, "step", "3").returncode == 0
        wait_until(lambda: status(run.reach[1], run.run_id) == ("paused", 3), 20,
                   "3 ticks stepped from tick 0")
        assert ctl(run.reach[1], run.run_id, "resume").returncode == 0
        assert run.process.wait(timeout=60) == 0
    finally:
        run.close()
    kinds = [e["kind"] for e in events(run.out) if e["kind"] in ("paused", "stepped", "resumed")]
    assert kinds == ["paused", "stepped", "paused", "resumed"]
    assert next(e for e in events(run.out) if e["kind"] == "paused")["tick"] == 0
    doc = paper("unicycle_rendezvous", 5.0, agents=4)
    assert_same_trajectory(run.out, doc)


@pytest.mark.parametrize(("args", "why"), [
    (("step", "0"), "step N: expected a whole number >= 1"),
    (("rate", "-1"), "rate FACTOR: expected a number >= 0"),
    (("rate",), "rate FACTOR: give the real-time factor"),
    (("pause", "now"), "pause takes no argument"),
])
def test_bad_commands_exit_2(args: tuple[str, ...], why: str) -> None:
    done = tether("ctl", "some-run", *args)
    assert done.returncode == 2 and why in done.stderr and "Traceback" not in done.stderr


def test_with_secure_only_the_operator_may_control_the_run(tmp_path: Path) -> None:
    doc = paper("unicycle_rendezvous", 30.0, agents=4, realtime=1.0)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
                            str(out), "-q", "--secure", "--no-recorder"], cwd=ROOT,
                           env=os.environ | {"RUST_LOG": ACL_TRACE}, stderr=subprocess.PIPE,
                           text=True)
    try:
        wait_until(lambda: any(e["kind"] == "run_start" for e in events(out))
                   or run.poll() is not None, 60, "the run to start")
        run_id = next(e["run_id"] for e in events(out) if e["kind"] == "run_start")
        secrets = out / "secrets"
        agent = tether("ctl", run_id, "status", "-c", str(secrets / "agent-r0.json5"),
                       "--timeout", "3")
        assert agent.returncode == 1 and "no world of run" in agent.stderr  # refused by zenoh
        operator = tether("ctl", run_id, "status", "-c", str(secrets / "operator.json5"))
        assert operator.returncode == 0 and "running at tick" in operator.stdout, operator
        stopped = tether("ctl", run_id, "stop", "enough", "-c", str(secrets / "operator.json5"))
        assert stopped.returncode == 0 and "stopping" in stopped.stdout
        assert run.wait(timeout=60) == 0  # an operator's stop is what was asked: no failure
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and metrics["stop_reason"] == "enough"
    assert metrics["stopped_by"] == "operator"
    router_log = (out / "logs" / "router.log").read_text()
    # ctl waits for the world's token first: an agent may not even watch it.
    assert any("Username(agent-r0)" in x and "is unauthorized to" in x
               and ("ctl" in x or "alive/world/world" in x) for x in router_log.splitlines())
