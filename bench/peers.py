"""The bare lock-step loops of two co-simulation peers, HELICS and Mosaik (issue 25).

Each is uf_formation's shape with nothing computed: a world and one process per agent,
one round trip per step (the world sends each agent a sensor message of the size of
Tether's, each agent answers a command of the size of Tether's, and the world waits for
every answer before the next step), as many steps as the scenario has ticks. The suite
runs them next to Tether's uf_formation rows, so the ratios compare one machine at one
time. They need the ``bench`` extra: ``bash deploy/install.sh bench``.
"""

from __future__ import annotations

import importlib.util
import time

from tether_orchestrator.starters import Child, Children

# the distribution that provides each peer's modules
EXTRA = {"helics": ("helics",), "mosaik": ("mosaik", "mosaik_api_v3")}


def missing() -> list[str]:
    """The peers' modules that are not installed (none with the bench extra)."""
    return [m for mods in EXTRA.values() for m in mods if importlib.util.find_spec(m) is None]


def missing_message(modules: list[str]) -> str:
    verb = "is" if len(modules) == 1 else "are"
    return (f"The peers' rows need {', '.join(modules)}, which {verb} not installed: "
            "install the bench extra with 'bash deploy/install.sh bench' (or dev, which "
            "includes it).")


def wait_for(children: Children, lead: Child, peer: str, timeout: float = 900.0) -> None:
    """Until ``lead`` has ended well; RuntimeError as soon as any child fails (a failed
    agent would leave the others waiting for it), or at the timeout."""
    end = time.monotonic() + timeout
    while lead.exited() != 0:
        failed = next((c for c in children.dead() if c.exited() != 0), None)
        if failed is not None:
            raise RuntimeError(f"{peer}'s loop failed. " + failed.death_message("in the loop"))
        if time.monotonic() > end:
            raise RuntimeError(f"{peer}'s loop did not end within {timeout:g} s.")
        time.sleep(0.05)  # polls the children's exits (waitpid has no timeout)


def peer_rate(peer: str, agents: int, steps: int, sensor_bytes: int, command_bytes: int,
              core: str = "ipc") -> float:
    """Steps per second of ``peer``'s loop (``core``: HELICS's core type)."""
    if gone := [m for m in EXTRA[peer] if importlib.util.find_spec(m) is None]:
        raise SystemExit(missing_message(gone))
    if peer == "helics":
        from peer_helics import helics_rate

        return helics_rate(core, agents, steps, sensor_bytes, command_bytes)
    from peer_mosaik import mosaik_rate

    return mosaik_rate(agents, steps, sensor_bytes, command_bytes)

