"""The end of a distributed run is no agent death.

Agent processes exit by themselves on the world's run_stop. An orchestrator
that took those exits for deaths published ``agent_died`` (and could restart
agents) on the run's events key after the run had completed; the world had
closed events.jsonl by then, so only a subscriber on the bus saw them. These
tests are such a subscriber: a zenoh client of a router (zenoh and msgpack
only, as any outside tool), with the run connected to the same router.

The orchestrator could see the agents end only while the world still ran
after its run_stop (it follows the run until the world exits): a few
milliseconds, so the spurious deaths came in about half of the runs. The
tests hold that window open (SIGSTOP the world) until every agent process
has exited and the orchestrator has reaped it, which is what a world slow to
close (a large run, a loaded machine) does, so that they fail every time.

A SIGSTOP can land while the world is still sending its run_stop to the agents
(peers, each on its own link): those would wait for a run_stop that never comes
(seen once in CI). So the client, as it stops the world, repeats the run_stop
it got, through the router, which is never stopped.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import yaml
import zenoh

from proctools import wait_until
from runkit import ROOT, assert_made_as_asked
from scenkit import paper
from test_router import (
    Router,
    router,  # noqa: F401  (the fixture)
)

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]
DURATION_S, TICKS = 3.0, 30  # uf_formation's dt is 0.1 s
DEADLINE_S = 120.0
# Published for an agent process that ended; a run that completes has neither.
DEATHS = {"agent_died", "agent_restarted"}
FLUSH_KEY = "test/run_end/flush"


class Outside:
    """A zenoh client of the router, subscribed to every run's events and states;
    ``on_stop`` and ``on_tick`` are called in zenoh's callback thread."""

    def __init__(self, endpoint: str) -> None:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        self.endpoint = endpoint
        self.session = zenoh.open(config)
        self.events: list[dict[str, Any]] = []
        self.stopped = threading.Event()
        self.flushed = threading.Event()
        self.on_stop: Callable[[zenoh.Sample], None] = lambda sample: None
        self.on_tick: Callable[[int], None] = lambda tick: None
        self.subscribers = [
            self.session.declare_subscriber("tether/*/world/events", self._on_event),
            self.session.declare_subscriber("tether/*/world/state", self._on_state),
            self.session.declare_subscriber(FLUSH_KEY, lambda _: self.flushed.set()),
        ]

    def _on_event(self, sample: zenoh.Sample) -> None:
        event = msgpack.unpackb(sample.payload.to_bytes())
        self.events.append(event)
        if event.get("kind") == "run_stop" and not self.stopped.is_set():
            self.stopped.set()  # first: our own repeat of it comes back to us
            self.on_stop(sample)

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.on_tick(int(msgpack.unpackb(sample.payload.to_bytes())["tick"]))

    def kinds(self) -> list[str]:
        return [str(e.get("kind")) for e in self.events]

    def after_stop(self) -> list[str]:
        kinds = self.kinds()
        return kinds[kinds.index("run_stop") + 1:]

    def flush(self) -> None:
        """Until a put made now through the router has come back: everything the router
        had before (the orchestrator's last events) has arrived by then. From a second
        session: a put to a session's own subscriber never leaves it."""
        with Outside(self.endpoint) as other:  # repeated: the first may precede routing
            wait_until(lambda: (other.session.put(FLUSH_KEY, b"."), self.flushed.wait(0.05))[1],
                       30.0, "a put through the router")

    def __enter__(self) -> Outside:
        return self

    def __exit__(self, *_: object) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()
        self.session.close()


@pytest.fixture
def outside(router: Router) -> Iterator[Outside]:  # noqa: F811
    with Outside(router.endpoint) as bus:
        yield bus


def children_of(pid: int) -> dict[int, str]:
    """pid -> log name of each child of ``pid``, zombies too (until it reaps them): a
    service's stdout is its log, DIR/logs/NAME.log ("" for a zombie: no fds)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and _stat(entry.name)[1:2] == [str(pid)]:
            found[int(entry.name)] = ""
            with contextlib.suppress(OSError):
                found[int(entry.name)] = Path(os.readlink(entry / "fd" / "1")).stem
    return found


def _stat(pid: str) -> list[str]:
    """/proc/PID/stat after the command name: state, parent, ... ([] once it is gone)."""
    try:
        return (Path("/proc") / pid / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return []


def signal_if_there(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, sig)


def state(pid: int) -> str:
    """The process's state letter (R, S, T: stopped, Z: zombie), "" once it is gone."""
    return (_stat(str(pid)) or [""])[0]


def assert_held(world: int) -> None:
    """The world stopped (a signal takes effect when the process next runs), rather than
    exited before the SIGSTOP: else the window would not have been held open."""
    wait_until(lambda: state(world) in ("T", "Z", ""), 30.0, "the world to stop")
    assert state(world) == "T", "the world exited before it could be held: nothing was tested"


def start(tmp_path: Path, doc: dict[str, Any], endpoint: str) -> tuple[subprocess.Popen[str],
                                                                          int]:
    """`tether run` of ``doc`` through the router; the process and its world's pid."""
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    run = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out",
         str(tmp_path / "run"), "-q", "--no-recorder", "-e", endpoint],
        cwd=ROOT, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: "world" in children_of(run.pid).values(), 60.0, "the world process")
    return run, next(p for p, name in children_of(run.pid).items() if name == "world")


def finish(run: subprocess.Popen[str], world: int, outside: Outside) -> None:
    """Until the agent processes have exited and the orchestrator has reaped them (so
    it has seen them end); then let the world go and wait for the orchestrator."""
    wait_until(lambda: set(children_of(run.pid)) <= {world}, 60.0,
               "every agent process to exit and be reaped by the orchestrator")
    signal_if_there(world, signal.SIGCONT)
    _, stderr = run.communicate(timeout=DEADLINE_S)
    assert run.returncode == 0, stderr
    outside.flush()


def test_a_completed_run_publishes_no_agent_death(tmp_path: Path, router: Router,  # noqa: F811
                                                  outside: Outside) -> None:
    doc = paper("uf_formation", DURATION_S)  # 20 agent processes
    run, world = start(tmp_path, doc, router.endpoint)

    def hold(sample: zenoh.Sample) -> None:
        signal_if_there(world, signal.SIGSTOP)
        outside.session.put(sample.key_expr, sample.payload)  # see the module's docstring

    outside.on_stop = hold
    try:
        assert outside.stopped.wait(DEADLINE_S), "no run_stop on the bus"
        assert_held(world)
        finish(run, world, outside)
    finally:
        signal_if_there(world, signal.SIGCONT)  # never leave it frozen
    stop = next(e for e in outside.events if e["kind"] == "run_stop")
    assert stop["status"] == "completed" and stop["tick"] == TICKS
    assert not DEATHS & set(outside.after_stop()), outside.after_stop()
    assert not DEATHS & set(outside.kinds()), outside.kinds()  # nothing died at all
    assert_made_as_asked(tmp_path / "run", doc, "--no-recorder", "-e", router.endpoint)


def test_a_death_after_the_last_tick_is_not_restarted(tmp_path: Path,
                                                      router: Router,  # noqa: F811
                                                      outside: Outside) -> None:
    """An agent process SIGKILLed once the last state is out (the world held there): no
    death is reported, nothing is restarted, and the run completes."""
    doc = paper("uf_formation", DURATION_S)
    run, world = start(tmp_path, doc, router.endpoint)
    last = threading.Event()

    def on_tick(tick: int) -> None:
        if tick == TICKS and not last.is_set():
            signal_if_there(world, signal.SIGSTOP)
            last.set()

    outside.on_tick = on_tick
    try:
        assert last.wait(DEADLINE_S), "no last state on the bus"
        assert_held(world)
        # Any agent still running: if run_stop left before the world was held, the agents
        # are exiting by themselves (it takes them ~0.3 s; this takes milliseconds).
        victim = next(p for p, name in children_of(run.pid).items()
                      if name.startswith("agent-") and state(p) not in ("Z", ""))
        os.kill(victim, signal.SIGKILL)
        wait_until(lambda: victim not in children_of(run.pid), 60.0,
                   "the orchestrator to reap the killed agent")
        signal_if_there(world, signal.SIGCONT)
        assert outside.stopped.wait(DEADLINE_S), "no run_stop on the bus"
        finish(run, world, outside)
    finally:
        signal_if_there(world, signal.SIGCONT)
    assert not DEATHS & set(outside.kinds()), outside.kinds()
    run_dir = tmp_path / "run"
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    assert not DEATHS & {e["kind"] for e in events}
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["ticks"] == TICKS
    assert metrics["processes_started"] == 21  # the world and 20 agents: no restart
