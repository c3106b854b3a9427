"""`up` and `down`: start the services of a plan in stages, drive the run, stop them.

tether-deploy's own Zenoh session is a client of the router; it sees the
services' liveliness tokens there, which proves they reach the router (not
just that their processes run). Between checks of the tokens it asks each
host whether the processes it started are still alive, so that a service
that dies at start-up is reported at once, with its host and its log.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tether_bus.config import open_session
from tether_core.errors import DeployError
from tether_deploy.plan import Plan, Service
from tether_deploy.transport import Target
from tether_orchestrator.attach import drive
from tether_orchestrator.follow import Follower, Progress
from tether_orchestrator.starters import Child, Children

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

Say = Callable[[str], None]
CHECK_EVERY_S = 1.0
EXIT_GRACE_S = 15.0  # after run_stop, for the world and the recorder to close their files


class HostCheck(Children):
    """The started services, as ``Follower.wait_for`` asks for "dead children".

    A dead service raises a DeployError naming its host and quoting its log;
    except the recorder, which the run can do without (as in ``tether run``):
    that is a warning, and its token is taken out of ``expected`` (the very set
    being waited on)."""

    def __init__(self, services: list[Service], expected: set[str], say: Say) -> None:
        super().__init__(Path())
        self.services = services
        self.expected = expected
        self.say = say
        self.checked = 0.0

    def dead(self) -> list[Child]:
        if time.monotonic() - self.checked < CHECK_EVERY_S:
            return []
        self.checked = time.monotonic()
        for service, why in dead_services(self.services):
            if service.name != "recorder":
                raise DeployError(service.target.name, why)
            self.say(f"  {service.target.name}: {why}\n  the run goes on without a recording")
            self.services.remove(service)
            self.expected -= service.tokens
        return []


def dead_services(services: list[Service]) -> list[tuple[Service, str]]:
    """The services that no longer run, each with what its log says."""
    by_host: dict[str, list[Service]] = {}
    for s in services:
        by_host.setdefault(s.target.name, []).append(s)
    out = []
    for group in by_host.values():
        state = group[0].target.status()
        for s in group:
            entry = state.get(s.name, {"alive": False, "log": "?", "tail": []})
            if not entry["alive"]:
                tail = "\n".join(f"    {line}" for line in entry["tail"]) or "    (empty)"
                out.append((s, f"{s.name} is not running; its log {entry['log']} ends:\n{tail}"))
    return out


def check_alive(services: list[Service]) -> None:
    """DeployError for the first service that no longer runs."""
    for service, why in dead_services(services):
        raise DeployError(service.target.name, why)


def start_stage(services: list[Service], say: Say) -> None:
    by_host: dict[str, list[Service]] = {}
    for s in services:
        by_host.setdefault(s.target.name, []).append(s)
    for host, group in by_host.items():
        pids = group[0].target.start([s.spec for s in group])
        say(f"  {host}: started " + ", ".join(f"{s.name} (pid {pids[s.name]})" for s in group))


def connect(plan: Plan, timeout: float, check: Callable[[], None]) -> Any:
    """A client session on the router, retrying until it answers or ``timeout``."""
    end = time.monotonic() + timeout
    while True:
        try:
            return open_session(plan.session_options)
        except Exception as exc:  # zenoh.ZError: not up yet, or unreachable
            if type(exc).__name__ != "ZError":
                raise
            if time.monotonic() > end:
                raise DeployError(plan.hosts.router.host or "router",
                                  f"cannot reach the router at {plan.connect} from here "
                                  f"within {timeout:g} s ({str(exc).splitlines()[0][:200]}); "
                                  "check the address and that its port is open") from None
        check()
        time.sleep(0.2)  # retry pacing: a client fails at once while the router is not up


def up(plan: Plan, scenario: Scenario, say: Say, progress: Progress | None = None,
       ) -> dict[str, Any]:
    """Start everything, run the scenario attached, return its metrics.

    On any failure (or Ctrl-C) every service this call started is stopped again.
    """
    timeout = plan.hosts.startup_timeout
    started: list[Service] = []
    skipped: set[str] = set()  # the recorder's token, if it died at start-up
    try:
        data = scenario.to_json().encode()
        for host in sorted({s.target.name for s in plan.services if s.stage > 0}):
            plan.targets[host].put(plan.scenario_files[host], data,
                                   new_run=host == plan.hosts.world.host)
        routers = plan.stage(0)
        if routers:
            router = routers[0]
            running = router.target.status().get("router", {})
            if running.get("alive"):
                say(f"  {router.target.name}: the router is already running "
                    f"(pid {running['pid']}); using it")
            else:
                start_stage(routers, say)
                started += routers
        with connect(plan, timeout, lambda: check_alive(started)) as session, \
                Follower(session, plan.run_id, say) as run:
            say(f"  reached the router at {plan.connect}")
            for stage in (1, 2):
                services = plan.stage(stage)
                start_stage(services, say)
                started += services
                tokens = set().union(*(s.tokens for s in plan.services if 0 < s.stage <= stage))
                tokens -= skipped
                watched = [s for s in started if not s.tokens & skipped]
                run.wait_for(tokens, timeout, HostCheck(watched, tokens, say))
                skipped |= {t for s in services for t in s.tokens} - tokens
                say(f"  alive: {_count([s for s in services if s.tokens - skipped])}")
            say(f"running {scenario.name} ({scenario.time.ticks} ticks)")
            metrics = drive(run, scenario, progress, first_state_timeout=timeout)
        linger = plan.hosts.recorder.linger if plan.hosts.recorder else 0.0
        _await_exit([s for s in started if s.stage > 0], EXIT_GRACE_S + linger, say)
        return metrics
    except BaseException:
        if started:
            say("stopping what this run started:")
            stop_services(started, say)
        raise


def _count(services: list[Service]) -> str:
    return ", ".join(s.name for s in services)


def _await_exit(services: list[Service], timeout: float, say: Say) -> None:
    """The world, recorder and agents end by themselves after run_stop; stop stragglers."""
    end = time.monotonic() + timeout
    left = services
    while left:
        states = {t.name: t.status() for t in {s.target for s in left}}
        left = [s for s in left if states[s.target.name].get(s.name, {}).get("alive")]
        if not left or time.monotonic() > end:
            break
        time.sleep(0.2)  # polling other machines' processes
    if left:
        say(f"  still running {timeout:g} s after the end of the run, stopping: {_count(left)}")
        stop_services(left, say)


def stop_services(services: list[Service], say: Say) -> None:
    """Agents first, the router last; one helper call per host and stage."""
    for stage in (2, 1, 0):
        by_host: dict[Target, list[str]] = {}
        for s in services:
            if s.stage == stage:
                by_host.setdefault(s.target, []).append(s.name)
        for target, names in by_host.items():
            try:
                _report(target, target.stop(only=names), say)
            except DeployError as exc:
                say(f"  {exc}")


def _report(target: Target, result: dict[str, str], say: Say) -> None:
    """What stop did, leaving out services that had ended by themselves."""
    for name, what in sorted(result.items()):
        if what != "not running":
            say(f"  {target.name}: {name} {what}")


def down(targets: list[Target], say: Say) -> list[str]:
    """Stop every service of the deployment on every host (routers last).

    Returns the hosts that could not be reached (after trying all of them)."""
    failed: list[str] = []
    stopped = 0
    for routers in (False, True):
        for target in targets:
            if target.name in failed:
                continue
            try:
                result = target.stop(only=["router"]) if routers else target.stop(keep=["router"])
            except DeployError as exc:
                say(f"  {exc}")
                failed.append(target.name)
                continue
            _report(target, result, say)
            stopped += sum(what != "not running" for what in result.values())
    say(f"  {stopped} service(s) stopped" if stopped else "  nothing was running")
    return failed
