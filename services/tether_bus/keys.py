"""Every key expression Tether uses, built here and nowhere else (DESIGN.md, "Key expressions").

All keys start with ``tether/{run}/`` so that runs, and tests running side by
side, never see each other's traffic.
"""

from __future__ import annotations

ROOT = "tether"
ROLES = ("world", "agent", "recorder", "orchestrator", "host")


def run_prefix(run: str) -> str:
    return f"{ROOT}/{run}"


def sensor(run: str, agent: str) -> str:
    """world -> agent: the agent's own reading."""
    return f"{run_prefix(run)}/agents/{agent}/sensor"


def command(run: str, agent: str) -> str:
    """agent -> world: the agent's own command."""
    return f"{run_prefix(run)}/agents/{agent}/command"


def all_commands(run: str) -> str:
    """What the world subscribes to; it checks each sample's key names a known agent."""
    return f"{run_prefix(run)}/agents/*/command"


def host_sensor(run: str, host: str) -> str:
    """world -> agent host (``--wire per-host``): each of the host's agents' own readings."""
    return f"{run_prefix(run)}/hosts/{host}/sensor"


def host_command(run: str, host: str) -> str:
    """agent host -> world (``--wire per-host``): one command per agent of the host."""
    return f"{run_prefix(run)}/hosts/{host}/command"


def all_host_commands(run: str) -> str:
    return f"{run_prefix(run)}/hosts/*/command"


def host_of(run: str, key: str, leaf: str) -> str | None:
    """The host id in ``tether/{run}/hosts/{id}/{leaf}``, or None if the key is not one."""
    return _ident(f"{run_prefix(run)}/hosts/", key, f"/{leaf}")


def state(run: str) -> str:
    """world -> anyone: every pose and applied command, once per tick."""
    return f"{run_prefix(run)}/world/state"


def events(run: str) -> str:
    """world, orchestrator -> anyone: faults, missed deadlines, edge breaks, start and stop."""
    return f"{run_prefix(run)}/world/events"


def history(run: str) -> str:
    """world queryable: past states and events, for a recorder that (re)joins late."""
    return f"{run_prefix(run)}/world/history"


def control(run: str) -> str:
    """orchestrator -> world: start and stop the clock (an addition to DESIGN.md's table)."""
    return f"{run_prefix(run)}/world/control"


def ctl(run: str) -> str:
    """world queryable: an operator's pause, resume, step, rate, status and stop (`tether
    ctl`), each acknowledged by a reply."""
    return f"{run_prefix(run)}/world/ctl"


def alive(run: str, role: str, ident: str) -> str:
    """A liveliness token: ``alive/{role}/{id}``."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {', '.join(ROLES)}")
    return f"{run_prefix(run)}/alive/{role}/{ident}"


def alive_all(run: str) -> str:
    return f"{run_prefix(run)}/alive/**"


def agent_of(run: str, key: str, leaf: str) -> str | None:
    """The agent id in ``tether/{run}/agents/{id}/{leaf}``, or None if the key is not one."""
    return _ident(f"{run_prefix(run)}/agents/", key, f"/{leaf}")


def _ident(head: str, key: str, tail: str) -> str | None:
    if not (key.startswith(head) and key.endswith(tail)):
        return None
    ident = key[len(head) : -len(tail)]
    return ident if ident and "/" not in ident else None


def parse_alive(run: str, key: str) -> tuple[str, str] | None:
    """(role, id) of a liveliness key of this run, or None."""
    head = f"{run_prefix(run)}/alive/"
    if not key.startswith(head):
        return None
    parts = key[len(head) :].split("/")
    if len(parts) != 2 or parts[0] not in ROLES:
        return None
    return parts[0], parts[1]
