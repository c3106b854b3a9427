"""`tether run --secure`: a router for the run that authenticates and filters every session.

The orchestrator starts a `tether router` child with access control rules
(tether_bus.security) on a free loopback port; every other process, the
orchestrator included, is a client of it with its own user and password. The
user of a service process is its log name (``world``, ``recorder``,
``agent-ID``, ``host-FIRST-LAST``), the orchestrator's is ``orchestrator``.
An operator's credential, ``DIR/secrets/operator.json5``, is the only one that may
use `tether ctl` on the run. Credentials are made for the run in ``DIR/secrets/``
(mode 0700, files 0600),
reach each child as a ``-c`` config file (never on a command line) and are
deleted when the run ends: the router that knew them is gone by then.
"""

from __future__ import annotations

import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tether_bus.config import ZenohOptions
from tether_bus.security import Member, SecretFiles, write_secrets
from tether_core.errors import SimulationError
from tether_orchestrator.starters import (
    RECORDER,
    ROUTER,
    WORLD,
    Child,
    ServiceSpec,
    free_port,
    tether_command,
)

ORCHESTRATOR = "orchestrator"
OPERATOR = "operator"  # the orchestrator's own user (it is no child process)
SECRETS_DIR = "secrets"


@dataclass
class SecureBus:
    """The run's credentials and router; :meth:`options` is each process's zenoh config."""

    run_id: str
    directory: Path
    endpoint: str = field(default_factory=lambda: f"tcp/127.0.0.1:{free_port()}")
    files: SecretFiles | None = None

    @classmethod
    def for_run(cls, run_dir: Path, run_id: str) -> SecureBus:
        return cls(run_id, run_dir / SECRETS_DIR)

    def options(self, user: str) -> ZenohOptions:
        """The session options of ``user``: its config file (written by :meth:`router_spec`)."""
        return ZenohOptions(config=str(self.directory / f"{user}.json5"))

    def router_spec(self, specs: list[ServiceSpec], connect_timeout: float) -> ServiceSpec:
        """Write every process's credentials and the router's rules; the router's spec.

        A process is an agent process if it hosts agents; the rest are named by role.
        """
        # The operator's credential (tether ctl -c DIR/secrets/operator.json5): the only one
        # that may control the run.
        members = [Member(ORCHESTRATOR, "orchestrator"), Member(OPERATOR, "operator")]
        for spec in specs:
            if spec.agents:  # the host id exists in the per-host wire mode only
                members.append(Member(spec.name, "agent", spec.agents, spec.host))
            elif spec.name in (WORLD, RECORDER):
                members.append(Member(spec.name, spec.name))  # type: ignore[arg-type]
            else:
                raise ValueError(f"no access rules for the {spec.name} process")
        self.files = write_secrets(self.directory, self.run_id, members, self.endpoint,
                                   connect_timeout)
        options = ZenohOptions(config=str(self.files.router))
        return ServiceSpec(ROUTER, tether_command(ROUTER, *options.argv()),
                           _router_target(options))

    def wait_for_router(self, router: Child, timeout: float) -> None:
        """Until the router accepts connections; at once if it dies (a bad rule, a port
        taken), rather than every client timing out on its own."""
        host, port = self.endpoint.removeprefix("tcp/").rsplit(":", 1)
        end = time.monotonic() + timeout
        while True:
            if router.exited() is not None:
                raise SimulationError(router.death_message("before the run started"))
            try:
                socket.create_connection((host, int(port)), timeout=0.2).close()
                return
            except OSError:
                if time.monotonic() > end:
                    raise SimulationError(f"The router did not listen on {self.endpoint} "
                                          f"within {timeout:g} s.") from None
                time.sleep(0.05)  # polling a port that is not open yet

    def remove(self) -> None:
        shutil.rmtree(self.directory, ignore_errors=True)


def _router_target(options: ZenohOptions) -> Callable[[], int]:
    def target() -> int:
        from tether_bus.process import service_setup
        from tether_router.service import serve

        service_setup()
        return serve(options)

    return target
