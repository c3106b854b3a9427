"""`tether run --secure`: the rules tether_bus.security builds, and a real secure run in
which a process holding agent r0's credentials tries to act as agent r1 and is refused
by zenoh's router, while the run's trajectory stays the in-process one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from proctools import kill_all, leftovers, wait_until
from runkit import ROOT, assert_made_as_asked, assert_same_trajectory, run_document, tether
from scenkit import paper
from tether_bus import keys, security
from tether_bus.codec import decode, pack
from tether_bus.config import ZenohOptions, open_session
from tether_bus.security import Member
from tether_orchestrator.starters import free_port
from tether_schemas.wire import SensorMsg

RUN = "r-1"
# The router's access control logs each decision at trace level (zenoh 1.10's wording).
ACL_TRACE = "zenoh::net::routing::interceptor::access_control=trace"


def small(duration: float, n: int = 4) -> dict[str, Any]:
    return paper("unicycle_rendezvous", duration, agents=n)


def exprs(rules: list[dict[str, Any]], flow: str, message: str) -> set[str]:
    return {k for r in rules if flow in r["flows"] and message in r["messages"]
            for k in r["key_exprs"]}


# -- the rules (pure) ---------------------------------------------------------------------


def test_an_agent_process_may_use_only_its_own_keys() -> None:
    rules = security.rules_for(RUN, Member("host-a-b", "agent", ("a", "b")))
    assert exprs(rules, "ingress", "put") == {keys.command(RUN, "a"), keys.command(RUN, "b")}
    assert exprs(rules, "ingress", "declare_subscriber") == {
        keys.sensor(RUN, "a"), keys.sensor(RUN, "b"), keys.events(RUN)}
    assert exprs(rules, "egress", "put") == exprs(rules, "ingress", "declare_subscriber")
    assert exprs(rules, "ingress", "liveliness_token") == {keys.alive(RUN, "agent", "a"),
                                                          keys.alive(RUN, "agent", "b")}
    # It may learn that the world listens to commands (else zenoh drops its puts at the
    # source), and nothing about anyone else.
    assert exprs(rules, "egress", "declare_subscriber") == {keys.all_commands(RUN)}
    assert not exprs(rules, "ingress", "query") | exprs(rules, "ingress", "declare_queryable")
    assert all(r["permission"] == "allow" for r in rules)


def test_a_host_also_gets_its_host_keys() -> None:
    rules = security.rules_for(RUN, Member("h", "agent", ("a",), host="h1"))
    assert keys.host_command(RUN, "h1") in exprs(rules, "ingress", "put")
    assert keys.host_sensor(RUN, "h1") in exprs(rules, "ingress", "declare_subscriber")
    assert keys.alive(RUN, "host", "h1") in exprs(rules, "ingress", "liveliness_token")


def test_only_the_world_may_put_sensor_and_state_keys() -> None:
    members = [Member("world", "world"), Member("recorder", "recorder"),
               Member("orchestrator", "orchestrator"), Member("agent-a", "agent", ("a",))]
    acl = security.access_control(RUN, members)
    assert acl["default_permission"] == "deny" and acl["enabled"]
    by_user = {p["id"]: [r for r in acl["rules"] if r["id"] in p["rules"]]
               for p in acl["policies"]}
    for user, rules in by_user.items():
        puts = exprs(rules, "ingress", "put")
        assert (keys.state(RUN) in puts) == (user == "world"), user
        assert any("sensor" in k for k in puts) == (user == "world"), user
    assert keys.history(RUN) in exprs(by_user["recorder"], "ingress", "query")
    assert keys.history(RUN) in exprs(by_user["world"], "ingress", "declare_queryable")
    assert exprs(by_user["orchestrator"], "ingress", "put") == {keys.control(RUN),
                                                                keys.events(RUN)}
    assert [s["usernames"] for s in acl["subjects"]] == [[m.user] for m in members]


def test_users_are_unique_and_the_router_name_is_reserved() -> None:
    with pytest.raises(ValueError, match="twice"):
        security.access_control(RUN, [Member("w", "world"), Member("w", "recorder")])
    with pytest.raises(ValueError, match="reserved"):
        security.access_control(RUN, [Member("router", "world")])
    with pytest.raises(ValueError, match="':'"):
        security.dictionary({"a:b": "x"})


def test_secrets_are_private_and_zenoh_accepts_the_router_config(tmp_path: Path) -> None:
    members = [Member("world", "world"), Member("agent-a", "agent", ("a",))]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    files = security.write_secrets(tmp_path / "s", RUN, members, endpoint, 5.0)
    assert files.directory.stat().st_mode & 0o777 == 0o700
    for path in files.directory.iterdir():
        assert path.stat().st_mode & 0o777 == 0o600, path
    lines = (files.directory / "users.txt").read_text().splitlines()
    passwords = dict(line.split(":", 1) for line in lines)
    assert sorted(passwords) == ["agent-a", "world"]
    world = json.loads(files.clients["world"].read_text())
    assert world["transport"]["auth"]["usrpwd"]["password"] == passwords["world"]
    assert passwords["agent-a"] not in files.clients["world"].read_text()
    # A real router starts with it: zenoh checks the rule, subject and policy lists.
    # (open_session, not zenoh.open: it records that this process may no longer fork.)
    with open_session(ZenohOptions(config=str(files.router))) as router:
        assert str(router.info.zid())


# -- real secure runs ---------------------------------------------------------------------


@pytest.fixture
def no_leftovers(tmp_path: Path) -> Iterator[None]:
    yield
    try:
        wait_until(lambda: not leftovers(tmp_path), 15.0, "every process of the test to exit")
    finally:
        kill_all(leftovers(tmp_path))


def run_id_of(out: Path) -> str | None:
    """The run id, from the world's run_start event (written when the clock starts)."""
    try:
        first = (out / "events.jsonl").read_text().splitlines()[:1]
    except OSError:
        return None
    event = json.loads(first[0]) if first else {}
    return event.get("run_id") if event.get("kind") == "run_start" else None


class Rogue:
    """A session with agent ``own``'s credentials that reads and writes as ``other``."""

    def __init__(self, config: Path, run: str, own: str, other: str) -> None:
        self.run, self.own, self.other = run, own, other
        self.session = open_session(ZenohOptions(config=str(config)))
        self.ticks: list[int] = []  # readings on its own sensor key
        self.stolen: list[str] = []  # anything on another's sensor key
        s = self.session
        self.subs = [
            s.declare_subscriber(keys.sensor(run, own), self._on_own),
            s.declare_subscriber(keys.sensor(run, other), self._on_other),
            s.declare_subscriber(keys.sensor(run, "*"), self._on_other),
        ]

    def _on_own(self, sample: Any) -> None:
        self.ticks.append(decode(sample.payload.to_bytes(), SensorMsg).tick)

    def _on_other(self, sample: Any) -> None:
        if str(sample.key_expr) != keys.sensor(self.run, self.own):
            self.stolen.append(str(sample.key_expr))

    def attack(self, rounds: int) -> None:
        """On each of ``rounds`` readings: well-formed commands for the other agent (this
        tick and the next, so one would be applied), and garbage on its own command key
        (allowed: the world receives it and drops it as malformed)."""
        for _ in range(rounds):
            seen = len(self.ticks)

            def next_reading(seen: int = seen) -> bool:
                return len(self.ticks) > seen

            wait_until(next_reading, 10.0, "the next reading")
            tick = self.ticks[-1]
            for k in (tick, tick + 1):
                self.session.put(keys.command(self.run, self.other),
                                 pack({"kind": "command", "tick": k, "control": [9.0, 9.0],
                                       "phi": 0.0}))
            self.session.put(keys.command(self.run, self.other), b"garbage")
            self.session.put(keys.command(self.run, self.own), b"garbage")

    def close(self) -> None:
        self.session.close()


def cannot_connect(config: dict[str, Any], path: Path) -> bool:
    import zenoh

    config["connect"]["timeout_ms"] = {"client": 1000}
    path.write_text(json.dumps(config))
    try:
        open_session(ZenohOptions(config=str(path))).close()
    except zenoh.ZError:
        return True
    return False


@pytest.mark.e2e
def test_a_rogue_agent_is_refused_by_the_router(tmp_path: Path, no_leftovers: None) -> None:
    doc = paper("unicycle_rendezvous", 6.0, agents=4,
                realtime=1.0)  # paced, so the rogue acts while the run goes on
    path, out = tmp_path / "s.yaml", tmp_path / "run"
    path.write_text(yaml.safe_dump(doc))
    own, other = doc["agents"][0]["id"], doc["agents"][1]["id"]
    flags = ["--secure", "--no-recorder"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out", str(out), "-q",
         *flags],
        cwd=ROOT, env=os.environ | {"RUST_LOG": ACL_TRACE}, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: run_id_of(out) is not None, 60.0, "the run to start")
        run = run_id_of(out)
        assert run is not None
        secrets_dir = out / "secrets"
        assert secrets_dir.stat().st_mode & 0o777 == 0o700
        mine = json.loads((secrets_dir / f"agent-{own}.json5").read_text())
        rogue = Rogue(secrets_dir / f"agent-{own}.json5", run, own, other)
        try:
            wait_until(lambda: len(rogue.ticks) >= 2, 10.0, "readings on the rogue's own key")
            rogue.attack(rounds=5)
            assert rogue.stolen == []  # while its own subscriber got every reading
        finally:
            rogue.close()
        wrong = json.loads(json.dumps(mine))
        wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
        anonymous = json.loads(json.dumps(mine))
        del anonymous["transport"]
        assert cannot_connect(wrong, tmp_path / "wrong.json5")
        assert cannot_connect(anonymous, tmp_path / "anonymous.json5")
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert_made_as_asked(out, doc, *flags)
    assert not (out / "secrets").exists()  # the run's credentials are gone with its router

    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    dropped = {e["key"]: e["reason"] for e in events if e["kind"] == "command_dropped"}
    # The rogue's puts reach the world where the rules allow them (its own key)...
    assert dropped.get(keys.command(run, own)) == "malformed"
    # ...and never where they do not: the world saw nothing on the other agent's key.
    assert keys.command(run, other) not in dropped
    assert_same_trajectory(out, doc)
    # The refusals are zenoh's: the router's access control logged them.
    router_log = (out / "logs" / "router.log").read_text()
    denied = [x for x in router_log.splitlines()
              if f"Username(agent-{own})" in x and "is unauthorized to" in x]
    assert any(f"Put (ingress) on {keys.command(run, other)}" in x for x in denied)
    assert any(f"Declare/Undeclare Subscriber (ingress) on {keys.sensor(run, other)}" in x
               for x in denied)


@pytest.mark.e2e
@pytest.mark.parametrize("wire", ["per-agent", "per-host"])
def test_a_secure_run_with_hosts_and_a_recorder(tmp_path: Path, no_leftovers: None,
                                                wire: str) -> None:
    """Hosts of two agents: per-agent keys, or (per-host wire) the host's own keys."""
    doc = small(duration=2.0)
    out = run_document(doc, tmp_path, "--secure", "--agents-per-process", "2", "--wire", wire)
    assert_same_trajectory(out, doc)
    logs = sorted(p.name for p in (out / "logs").iterdir())
    assert "router.log" in logs and "recorder.log" in logs
    assert (out / "recording.rrd").stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["commands_dropped"] == 0
    assert metrics["missed_deadlines"] == 0


@pytest.mark.parametrize("flags", [["--inprocess"], ["-e", "tcp/127.0.0.1:7447"],
                                   ["--attach", "--run", "x"]])
def test_secure_refuses_flags_it_cannot_honour(tmp_path: Path, flags: list[str]) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(small(duration=1.0)))
    result = tether("run", str(path), "--out", str(tmp_path / "run"), "--secure", *flags)
    assert result.returncode == 2
    assert "--secure" in result.stderr and flags[0] in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.e2e
def test_a_router_that_cannot_start_fails_the_run_at_once(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_leftovers: None) -> None:
    import time

    from tether_core.errors import SimulationError
    from tether_orchestrator.distributed import run_distributed
    from tether_schemas.loading import parse_scenario
    from tether_world.rundir import RunDirectory

    real = security.access_control
    # zenoh refuses an access control section without all three lists.
    monkeypatch.setattr(security, "access_control",
                        lambda run, members: {**real(run, members), "policies": None})
    run = RunDirectory.create(tmp_path / "run")
    started = time.monotonic()
    with pytest.raises(SimulationError, match="router process exited") as info:
        run_distributed(parse_scenario(small(duration=1.0)), run, ZenohOptions(),
                        secure=True, startup_timeout=60.0)
    assert "policies" in str(info.value)  # the router's own words, from its log
    assert time.monotonic() - started < 30.0  # not the clients' 60 s connect timeout
    assert not (tmp_path / "run" / "secrets").exists()
