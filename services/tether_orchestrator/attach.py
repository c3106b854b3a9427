"""`tether run --attach`: drive a run whose services were started elsewhere.

The world, the agents (and a recorder) were started by hand, by systemd or by
tether-deploy, on any machines, all with the same ``--run RUN`` and connected
to the same Zenoh network (usually a router: ``-m client -e tcp/ROUTER:7447``).
This opens one session there and then does what the distributed orchestrator
does once its children are up:

1. wait for the liveliness token of every expected service, and name the
   missing ones at the deadline;
2. publish ``start`` on ``world/control``;
3. follow ``world/state`` for progress; if the world's or an agent's token
   goes away, stop the run with a reason (as ``tether run`` does when a child
   dies); the recorder's loss is only a warning, as in ``tether run``;
4. return the metrics of the world's ``run_stop`` event (the run directory
   itself is on the world's machine), with how the run was made as far as it can
   be seen from here (:func:`how_made`).

Ctrl-C publishes ``stop`` with a reason, waits for ``run_stop`` and re-raises.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from tether_bus import keys
from tether_bus.codec import pack
from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import SimulationError
from tether_orchestrator.distributed import Progress, Watch, await_tokens
from tether_orchestrator.starters import Children

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

WORLD = "world/world"
RECORDER = "recorder/recorder"
# How long to wait for run_stop once the world was told to stop, or its token went away.
STOP_GRACE_S = 10.0
Say = Callable[[str], None]
# Seen when peers on different machines listen only on loopback (the default):
# the router does not forward between peers, so the world never hears the agents.
NO_FIRST_STATE = (
    "the world did not start the clock: it has not seen every agent's liveliness token on "
    "its own links. In peer mode across machines every service must listen on an address "
    "the others reach (-l tcp/ADDRESS:0), or use -m client")


def how_made(scenario: Scenario) -> dict[str, Any]:
    """What tether_orchestrator.distributed.how_made says of a run it started, as far as
    an attached orchestrator knows: per-agent wire (it waits for one token per agent;
    ``--wire per-host`` is refused with ``--attach``), one agent process per agent
    token (it cannot see how the agents were grouped into processes, so this is the
    most there can be), and no process started by it."""
    return {"wire": "per-agent", "agent_processes": len(scenario.agent_ids),
            "processes_started": 0}


def expected_services(scenario: Scenario, expect_recorder: bool) -> set[str]:
    """The tokens a run needs, as ``role/id``."""
    wanted = {WORLD} | {f"agent/{a}" for a in scenario.agent_ids}
    return wanted | {RECORDER} if expect_recorder else wanted


class Attached:
    """The orchestrator's side of one attached run, on an open session.

    Use as a context manager: the subscribers are declared on entry (before any
    wait, so that no token and no run_stop is missed) and undeclared on exit.
    """

    def __init__(self, session: Any, scenario: Scenario, run_id: str,
                 say: Say | None = None) -> None:
        self.session = session
        self.say: Say = say or (lambda _: None)
        self.scenario = scenario
        self.run_id = run_id
        self.watch = Watch(run_id)  # its ``stop``: the world's run_stop event, once it came
        self.expected: set[str] = set()  # whom the run needs: their loss stops it
        self.started_at = time.perf_counter()
        self.first_state = False  # has the world published state 0 yet?
        self._handles: list[Any] = []

    def __enter__(self) -> Attached:
        s = self.session
        self.control = s.declare_publisher(keys.control(self.run_id))
        self._handles = [
            s.liveliness().declare_subscriber(keys.alive_all(self.run_id), self.watch.on_token,
                                              history=True),
            s.declare_subscriber(keys.state(self.run_id), self._on_state),
            s.declare_subscriber(keys.events(self.run_id), self.watch.on_event),
        ]
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for handle in self._handles:
            handle.undeclare()

    def _on_state(self, sample: Any) -> None:
        self.first_state = True
        self.watch.on_state(sample)

    def wait_for(self, expected: set[str], timeout: float,
                 children: Children | None = None) -> None:
        """Until every ``role/id`` in ``expected`` is alive; SimulationError names the missing.

        ``children``, if given, is asked for dead processes meanwhile (tether-deploy
        passes one that checks the services it started on their hosts).
        """
        self.expected |= expected
        try:
            await_tokens(self.watch, expected, children or Children(Path()), timeout, self.say)
        except SimulationError as exc:
            raise SimulationError(
                f"{exc} Were they started with --run {self.run_id} and the same zenoh "
                "endpoints (-m/-e) as this orchestrator?") from None

    def drive(self, progress: Progress | None = None,
              first_state_timeout: float = 30.0) -> dict[str, Any]:
        """Start the clock, follow the run, return the metrics of its run_stop event.

        If state 0 does not come within ``first_state_timeout`` of the start, the
        world cannot see every agent (see :data:`NO_FIRST_STATE`): stop the run.
        """
        startup = time.perf_counter() - self.started_at
        ticks = self.scenario.time.ticks
        self.control.put(pack({"kind": "start", "reason": ""}))
        try:
            reason = self._follow(ticks, progress, time.monotonic() + first_state_timeout)
            if reason:
                self.stop(reason)
                if self.watch.stop is None:
                    raise SimulationError(f"The run was stopped because {reason}; the world "
                                          f"did not confirm within {STOP_GRACE_S:g} s.")
            if self.watch.stop is None:
                raise SimulationError(
                    f"The world service went away at tick {self.watch.tick} without reporting "
                    "the end of the run; see its log on its machine.")
        except KeyboardInterrupt:
            self.stop("interrupted (Ctrl-C)")
            raise
        stop = self.watch.stop
        metrics = dict(stop.get("metrics") or {})
        metrics.setdefault("status", stop.get("status", "failed"))
        metrics.setdefault("stop_reason", stop.get("reason", ""))
        metrics["startup_s"] = startup
        return metrics | how_made(self.scenario)

    def stop(self, reason: str) -> None:
        """Ask the world to end the run with ``reason`` and wait for its run_stop."""
        self.control.put(pack({"kind": "stop", "reason": reason}))
        self._wait_stop(STOP_GRACE_S)

    def _follow(self, ticks: int, progress: Progress | None, first_state_by: float) -> str:
        """Until run_stop: progress, and a stop reason if a service's token went away."""
        watch = self.watch
        while self.watch.stop is None:
            if not self.first_state and time.monotonic() > first_state_by:
                return NO_FIRST_STATE
            if progress is not None:
                progress(watch.tick, ticks, "paused" if watch.paused else "")
            if WORLD in watch.gone:
                self._wait_stop(2.0)  # run_stop is sent before the token goes; let it land
                return ""
            if RECORDER in watch.gone & self.expected:
                self.expected.discard(RECORDER)
                self.say(f"The recorder's liveliness token went away at tick {watch.tick}; "
                         "the run goes on, its recording may be incomplete.")
            lost = sorted((watch.gone & self.expected) - {WORLD})
            if lost:
                role, ident = lost[0].split("/", 1)
                return (f"the {role} {ident}'s liveliness token went away at tick "
                        f"{watch.tick} (its process ended or lost its network)")
            watch.changed.clear()
            watch.changed.wait(0.2)
        if progress is not None:
            progress(watch.tick, ticks, "")
        return ""

    def _wait_stop(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while self.watch.stop is None and time.monotonic() < end:
            self.watch.changed.clear()
            self.watch.changed.wait(0.1)


def run_attached(
    scenario: Scenario,
    run_id: str,
    zenoh_options: ZenohOptions,
    *,
    expect_recorder: bool = False,
    startup_timeout: float = 30.0,
    progress: Progress | None = None,
    say: Say | None = None,
) -> dict[str, Any]:
    """Run ``scenario`` on services already started with ``--run run_id``; its metrics.

    ``say`` gets warnings (the recorder went away). SimulationError if a service
    never came alive (named) or the world went away without ending the run.
    """
    with open_session(zenoh_options) as session, \
            Attached(session, scenario, run_id, say) as run:
        run.wait_for(expected_services(scenario, expect_recorder), startup_timeout)
        return run.drive(progress, first_state_timeout=startup_timeout)
