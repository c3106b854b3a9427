"""Access control for a run (`tether run --secure`): who may put, subscribe and query what.

One router, started for the run, authenticates every session by user name and
password (zenoh's ``transport/auth/usrpwd``) and enforces zenoh's access
control rules with ``default_permission: deny``. Every other session is a
client of it, so no session can route around the rules. Each process gets its
own user and only the keys its role needs (all built with :mod:`tether_bus.keys`):

- an agent process: put its agents' command keys (and its host's, in the
  per-host wire mode), subscribe their sensor keys and the events, declare their
  liveliness tokens;
- the world: put sensor, state and event keys, subscribe commands, control and
  events, watch liveliness, serve the history queryable;
- the recorder: subscribe state and events, watch liveliness, query the history;
- the orchestrator: put control and events, subscribe state and events, watch
  liveliness;
- the operator (`tether ctl` with ``DIR/secrets/operator.json5``): query the
  world's ``world/ctl``; nobody else may.

Zenoh 1.10 checks each message twice at the router: on *ingress* from the
sender's link and on *egress* towards each receiver, matching a rule's key
expressions by inclusion (a rule on ``agents/*/command`` covers the world's
subscriber on that same wildcard). Declarations need allowing too: a publisher
that may not learn of a subscriber (egress ``declare_subscriber``) has its puts
dropped at the source once zenoh knows nobody listens (measured), and a querier
likewise needs egress ``declare_queryable``.

Everything here is pure except :func:`write_secrets`.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from tether_bus import keys

Role = Literal["world", "recorder", "orchestrator", "agent", "operator"]
ROUTER_USER = "router"
# Clients start alongside the router; they retry this often until it listens.
RETRY_MS = {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 2}


@dataclass(frozen=True)
class Member:
    """One session's identity: its user name, role, and (agent processes) what it hosts."""

    user: str
    role: Role
    agents: tuple[str, ...] = ()
    host: str | None = None  # the host id in the per-host wire mode


@dataclass(frozen=True)
class Grants:
    """Key expressions one member may use, by kind of use."""

    put: tuple[str, ...] = ()
    # Subscribers' key expressions, as they declare them, for the keys in ``put``.
    listeners: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    watch: tuple[str, ...] = ()  # liveliness subscribers and queries
    query: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()  # queryables


def grants(run: str, member: Member) -> Grants:
    """What ``member`` may do in run ``run``; nothing else is allowed."""
    events, state, control = keys.events(run), keys.state(run), keys.control(run)
    history = (keys.history(run), keys.history(run) + "/**")  # selectors below it too
    alive = (keys.alive_all(run),)
    if member.role == "world":
        # One rule covers every agent's (and host's) key: "*" is a key expression chunk.
        sensors = (keys.sensor(run, "*"), keys.host_sensor(run, "*"))
        commands = (keys.all_commands(run), keys.all_host_commands(run))
        return Grants(put=(*sensors, state, events), listeners=(*sensors, state, events),
                      subscribe=(*commands, control, events), tokens=(keys.alive(run, "world",
                                                                                "world"),),
                      watch=alive, serve=(*history, keys.ctl(run)))
    if member.role == "recorder":
        return Grants(subscribe=(state, events),
                      tokens=(keys.alive(run, "recorder", "recorder"),),
                      watch=alive, query=history)
    if member.role == "operator":  # its world's token: is the run there at all?
        return Grants(query=(keys.ctl(run),), watch=(keys.alive(run, "world", "world"),))
    if member.role == "orchestrator":
        return Grants(put=(control, events), listeners=(control, events),
                      subscribe=(state, events), watch=alive)
    put = tuple(keys.command(run, a) for a in member.agents)
    listeners: tuple[str, ...] = (keys.all_commands(run),)  # the world's subscriber
    subscribe = (*(keys.sensor(run, a) for a in member.agents), events)
    tokens = tuple(keys.alive(run, "agent", a) for a in member.agents)
    if member.host is not None:
        put += (keys.host_command(run, member.host),)
        listeners += (keys.all_host_commands(run),)
        subscribe += (keys.host_sensor(run, member.host),)
        tokens += (keys.alive(run, "host", member.host),)
    return Grants(put=put, listeners=listeners, subscribe=subscribe, tokens=tokens)


def _flows(g: Grants) -> list[tuple[str, str, tuple[str, ...]]]:
    """(flow, message, key expressions) triples that implement ``g`` at the router."""
    return [
        ("ingress", "put", g.put),
        ("egress", "declare_subscriber", g.listeners),
        ("ingress", "declare_subscriber", g.subscribe),
        ("egress", "put", g.subscribe),
        ("ingress", "liveliness_token", g.tokens),
        ("ingress", "declare_liveliness_subscriber", g.watch),
        ("ingress", "liveliness_query", g.watch),
        ("egress", "liveliness_token", g.watch),
        ("ingress", "query", g.query),
        ("egress", "declare_queryable", g.query),
        ("egress", "reply", g.query),
        ("ingress", "declare_queryable", g.serve),
        ("ingress", "reply", g.serve),
        ("egress", "query", g.serve),
    ]


def rules_for(run: str, member: Member) -> list[dict[str, Any]]:
    """The member's allow rules: one per flow and key set, with every message it covers."""
    merged: dict[tuple[str, tuple[str, ...]], list[str]] = {}
    for flow, message, exprs in _flows(grants(run, member)):
        if exprs:
            merged.setdefault((flow, tuple(sorted(set(exprs)))), []).append(message)
    return [{"id": f"{member.user}/{k}/{flow}/{'+'.join(messages)}", "permission": "allow",
             "flows": [flow], "messages": messages, "key_exprs": list(exprs)}
            for k, ((flow, exprs), messages) in enumerate(merged.items())]


def access_control(run: str, members: Iterable[Member]) -> dict[str, Any]:
    """The router's ``access_control`` section: deny by default, one subject per user."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    seen: set[str] = set()
    for member in members:
        if member.user in seen or member.user == ROUTER_USER:
            raise ValueError(f"user {member.user!r} is given twice or is reserved")
        seen.add(member.user)
        mine = rules_for(run, member)
        rules += mine
        subjects.append({"id": member.user, "usernames": [member.user]})
        policies.append({"id": member.user, "subjects": [member.user],
                         "rules": [r["id"] for r in mine]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def dictionary(passwords: dict[str, str]) -> str:
    """The router's usrpwd dictionary: ``user:password`` lines."""
    for user, password in passwords.items():
        if ":" in user or ":" in password or "\n" in user + password:
            raise ValueError(f"user {user!r}: ':' and newlines cannot be in a dictionary entry")
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())


def router_config(run: str, members: Iterable[Member], endpoint: str,
                  dictionary_file: Path) -> dict[str, Any]:
    """The run's router: listens on ``endpoint``, authenticates, enforces the rules."""
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary_file)}}},
        "access_control": access_control(run, members),
    }


def client_config(endpoint: str, user: str, password: str,
                  connect_timeout: float) -> dict[str, Any]:
    """A client of the router: ``zenoh.open`` keeps retrying for ``connect_timeout`` s,
    since processes start together with the router and it listens ~0.5 s later."""
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint],
                    "timeout_ms": {"client": int(connect_timeout * 1000)},
                    "retry": RETRY_MS},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
    }


@dataclass(frozen=True)
class SecretFiles:
    """Where :func:`write_secrets` put the router's config and each user's."""

    directory: Path
    router: Path
    clients: dict[str, Path]


def _write_private(path: Path, text: str) -> None:
    """Readable by the owner only, from the moment it exists."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def write_secrets(directory: Path, run: str, members: list[Member], endpoint: str,
                  connect_timeout: float) -> SecretFiles:
    """Fresh passwords for every member; the dictionary, the router's config and one
    config per member (``USER.json5``), all mode 0600 in a 0700 ``directory``."""
    directory.mkdir(mode=0o700, parents=True, exist_ok=False)
    directory.chmod(0o700)  # whatever the umask
    passwords = {m.user: secrets.token_urlsafe(24) for m in members}
    users = directory / "users.txt"
    _write_private(users, dictionary(passwords))
    router = directory / f"{ROUTER_USER}.json5"
    _write_private(router, json.dumps(router_config(run, members, endpoint, users), indent=1))
    clients = {}
    for user, password in passwords.items():
        clients[user] = directory / f"{user}.json5"
        _write_private(clients[user], json.dumps(
            client_config(endpoint, user, password, connect_timeout), indent=1))
    return SecretFiles(directory, router, clients)


# -- runs without access control ------------------------------------------------------------

LOOPBACK_HOSTS = ("localhost", "::1")


def is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint`` (``tcp/HOST:PORT``, zenoh's form) listens on this machine only: a
    loopback address, or a unix socket; ``0.0.0.0`` and ``[::]`` are every interface."""
    proto, _, rest = endpoint.partition("/")
    if proto.startswith("unixsock"):
        return True
    address = rest.split("#", 1)[0].split("?", 1)[0].rsplit(":", 1)[0].strip("[]")
    return address in LOOPBACK_HOSTS or address.startswith("127.")


def exposed(endpoints: Iterable[str]) -> list[str]:
    """The endpoints that other machines may reach."""
    return [e for e in endpoints if not is_loopback(e)]


def unauthenticated_warning(endpoints: Iterable[str], who: str) -> str | None:
    """One line for a session that listens beyond loopback with no access control, or None.

    Malformed traffic cannot harm a run (every message is validated where it is received),
    but a well-formed one can: without ``--secure`` any process that reaches the port may
    publish a run's control messages or an agent's commands (docs/architecture.md)."""
    reachable = exposed(endpoints)
    if not reachable:
        return None
    return (f"warning: {who} listens on {', '.join(reachable)} without access control: any "
            "process that reaches it can publish on this run's keys (commands, stop). Use "
            "--secure, or a zenoh config with access_control (docs/architecture.md).")
