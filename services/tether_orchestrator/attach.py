"""`tether run --attach`: drive a run whose services were started elsewhere.

The world, the agents (and a recorder) were started by hand, by systemd or by
tether-deploy, on any machines, all with the same ``--run RUN`` and connected
to the same Zenoh network (usually a router: ``-m client -e tcp/ROUTER:7447``).
This opens one session there and follows the run with nothing of its own
(tether_orchestrator.follow.Follower, as the distributed orchestrator does once its
children are up, and tether-deploy):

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
from typing import TYPE_CHECKING, Any

from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import SimulationError
from tether_orchestrator.follow import (
    RECORDER_TOKEN,
    STOP_GRACE_S,
    WORLD_TOKEN,
    Follower,
    Progress,
    Say,
)

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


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
    wanted = {WORLD_TOKEN} | {f"agent/{a}" for a in scenario.agent_ids}
    return wanted | {RECORDER_TOKEN} if expect_recorder else wanted


def drive(run: Follower, scenario: Scenario, progress: Progress | None = None,
          first_state_timeout: float = 30.0) -> dict[str, Any]:
    """Start the clock, follow the run, return the metrics of its run_stop event (the run
    directory is on the world's machine).

    If state 0 does not come within ``first_state_timeout`` of the start, the world
    cannot see every agent (tether_orchestrator.follow.NO_FIRST_STATE): the run is
    stopped. SimulationError if the world went away without a run_stop.
    """
    startup = time.perf_counter() - run.started_at
    reason = run.follow(scenario.time.ticks, progress, first_state_timeout=first_state_timeout)
    stop = run.watch.stop
    if stop is None and reason:
        raise SimulationError(f"The run was stopped because {reason}; the world "
                              f"did not confirm within {STOP_GRACE_S:g} s.")
    if stop is None:
        raise SimulationError(
            f"The world service went away at tick {run.watch.tick} without reporting "
            "the end of the run; see its log on its machine.")
    metrics = dict(stop.get("metrics") or {})
    metrics.setdefault("status", stop.get("status", "failed"))
    metrics.setdefault("stop_reason", stop.get("reason", ""))
    metrics["startup_s"] = startup
    return metrics | how_made(scenario)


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
    with open_session(zenoh_options) as session, Follower(session, run_id, say) as run:
        run.wait_for(expected_services(scenario, expect_recorder), startup_timeout)
        return drive(run, scenario, progress, first_state_timeout=startup_timeout)
