"""The hosts file of tether-deploy: which machine runs which service, and how to reach it.

A YAML mapping, validated by pydantic (unknown keys are errors). Every problem
is reported as ``FILE: field.path: message``; docs/deploy.md has the format
and an example, and :func:`check_against` the rules that need the scenario.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from tether_bus.security import is_loopback, unauthenticated_warning
from tether_core.errors import HostsError, Problem, ScenarioError
from tether_schemas.loading import parse_yaml

MAX_FILE_BYTES = 1024 * 1024
DEFAULT_ROOT = "/tmp/tether-deploy"
DEFAULT_ROUTER_PORT = 7447

NAME_RE = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
ENDPOINT_RE = r"^(tcp|udp|tls|quic|ws)/.+:\d{1,5}$"
ABSOLUTE_RE = r"^/"
PATTERN_HELP = {NAME_RE: "a name of letters, digits, '_', '.' or '-' (at most 64)",
                ENDPOINT_RE: "a zenoh endpoint like tcp/10.0.0.1:7447",
                ABSOLUTE_RE: "an absolute path (services run in their log directory)"}
Name = Annotated[str, Field(pattern=NAME_RE)]
Endpoint = Annotated[str, Field(pattern=ENDPOINT_RE)]
AbsPath = Annotated[str, Field(pattern=ABSOLUTE_RE)]
Port = Annotated[int, Field(ge=1, le=65535)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Host(_Strict):
    """One machine, and how tether-deploy runs commands there (exactly one way)."""

    ssh: str | None = Field(None, min_length=1, description="ssh destination, user@host")
    netns: Name | None = Field(None, description="network namespace: ip netns exec NAME")
    local: bool = Field(False, description="this machine, no ssh")
    address: str | None = Field(None, min_length=1,
                                description="the address other hosts reach this one at")
    python: str | None = Field(None, min_length=1, description="the interpreter with Tether")
    log_dir: AbsPath | None = Field(None, description="logs and pid files here")
    listen: tuple[Endpoint, ...] = Field((), description="peer mode: listen endpoints")
    zenoh_config: AbsPath | None = Field(None, description="zenoh JSON5 file (-c)")

    @model_validator(mode="after")
    def _one_transport(self) -> Host:
        ways = [w for w, on in (("ssh", self.ssh), ("netns", self.netns), ("local", self.local))
                if on]
        if len(ways) > 1:
            raise ValueError(f"give one of ssh, netns, local; got {' and '.join(ways)}")
        return self

    @property
    def transport(self) -> str:
        return "netns" if self.netns else "local" if self.local else "ssh"

    def reach_address(self, name: str) -> str | None:
        """``address``, else what the transport implies (the ssh host, loopback)."""
        if self.address:
            return self.address
        if self.local:
            return "127.0.0.1"
        if self.netns:
            return None  # a namespace has no name others can resolve
        return (self.ssh or name).rsplit("@", 1)[-1]


class Router(_Strict):
    host: Name | None = Field(None, description="the host that runs it; omit for a router "
                                                "that is already running (give connect)")
    port: Port = DEFAULT_ROUTER_PORT
    listen: tuple[Endpoint, ...] = Field((), description="default tcp/[::]:PORT")
    connect: Endpoint | None = Field(None, description="where services reach it "
                                                       "(default tcp/ADDRESS:PORT)")

    @model_validator(mode="after")
    def _where(self) -> Router:
        if self.host is None and self.connect is None:
            raise ValueError("give host (tether-deploy starts the router there) or connect "
                             "(the endpoint of a router that is already running)")
        return self


class World(_Strict):
    host: Name
    runs: AbsPath | None = Field(None, description="run directories go in RUNS/RUN_ID there")


class Recorder(_Strict):
    host: Name
    viewer: Literal["none", "serve", "web", "foxglove"] = "none"
    viewer_bind: str = Field("127.0.0.1", min_length=1)
    viewer_port: Port = 9876
    web_port: Port = 9090
    foxglove_port: Port = 8765  # viewer: foxglove (the host needs the extra `foxglove`)
    linger: float = Field(0.0, ge=0)


class AgentGroup(_Strict):
    host: Name
    ids: tuple[Name, ...] | None = Field(None, min_length=1, description="these agents")
    count: int | None = Field(None, ge=1, description="the next COUNT agents")
    per_process: int = Field(1, ge=1, description="agents per process")

    @model_validator(mode="after")
    def _ids_or_count(self) -> AgentGroup:
        if self.ids is not None and self.count is not None:
            raise ValueError("give ids or count, not both")
        return self


class HostsFile(_Strict):
    name: Name | None = Field(None, description="deployment name (default: the file's stem)")
    mode: Literal["client", "peer"] = "client"
    python: str | None = Field(None, min_length=1)
    log_dir: AbsPath | None = None
    startup_timeout: float = Field(30.0, gt=0)
    hosts: dict[Name, Host] = Field(min_length=1)
    router: Router
    world: World
    recorder: Recorder | None = None
    agents: tuple[AgentGroup, ...] = Field(min_length=1)


def _format(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _problems(exc: ValidationError) -> list[Problem]:
    problems = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if p != "[key]")
        message = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            known = list(_section(loc).model_fields)
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            message = f"unknown key {loc[-1]!r}{hint}; expected one of: {', '.join(known)}"
        elif err["type"] == "string_pattern_mismatch":
            pattern = err["ctx"]["pattern"]
            message = f"expected {PATTERN_HELP.get(pattern, pattern)}; got {err['input']!r}"
        problems.append(Problem(_format(loc), message))
    return list(dict.fromkeys(problems))


def _section(loc: tuple[Any, ...]) -> type[BaseModel]:
    """The model whose key ``loc[-1]`` is: hosts.NAME.KEY, router.KEY, agents[k].KEY, ..."""
    if len(loc) == 3 and loc[0] == "hosts":
        return Host
    if len(loc) == 3 and loc[0] == "agents":
        return AgentGroup
    sections: dict[Any, type[BaseModel]] = {"router": Router, "world": World,
                                            "recorder": Recorder}
    return sections.get(loc[0], HostsFile) if len(loc) == 2 else HostsFile


def load_hosts(path: str | Path) -> HostsFile:
    """Read and validate a hosts file; HostsError names every problem's field."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()[: MAX_FILE_BYTES + 1]
    except OSError as exc:
        raise HostsError(f"cannot read the file: {exc.strerror or exc}", source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise HostsError("file larger than 1 MiB; that is not a hosts file", source)
    try:
        data = parse_yaml(raw.decode("utf-8"), source)
    except UnicodeDecodeError as exc:
        raise HostsError(f"not YAML: not UTF-8 text ({exc.reason} at byte {exc.start})",
                         source) from None
    except ScenarioError as exc:  # the YAML's own error, with its line and column
        raise HostsError([Problem("", f"not YAML: {p.message}") for p in exc.problems],
                         source) from None
    if not isinstance(data, dict):
        raise HostsError("expected a mapping with hosts, router, world and agents", source)
    try:
        hosts = HostsFile.model_validate(data)
    except ValidationError as exc:
        raise HostsError(_problems(exc), source) from None
    if hosts.name is None:
        stem = re.sub(r"[^A-Za-z0-9_.-]", "-", Path(path).stem) or "tether"
        hosts = hosts.model_copy(update={"name": stem})
    problems = _cross_checks(hosts)
    if problems:
        raise HostsError(problems, source)
    return hosts


def _cross_checks(h: HostsFile) -> list[Problem]:
    """References between sections, and a router every service can reach."""
    problems = []
    refs: list[tuple[str, str | None]] = [("router.host", h.router.host),
                                          ("world.host", h.world.host)]
    if h.recorder is not None:
        refs.append(("recorder.host", h.recorder.host))
    refs += [(f"agents[{k}].host", g.host) for k, g in enumerate(h.agents)]
    for path, name in refs:
        if name is not None and name not in h.hosts:
            problems.append(Problem(path, f"unknown host {name!r}; the hosts section has "
                                          f"{', '.join(sorted(h.hosts))}"))
    if problems:
        return problems
    rh = h.router.host
    if h.router.connect is None and rh is not None and h.hosts[rh].reach_address(rh) is None:
        problems.append(Problem(f"hosts.{rh}.address", "required for the router's host (a "
                                "netns host has no name others can resolve), or give "
                                "router.connect"))
    elif is_loopback(router_connect(h)):
        far = sorted({name for _, name in refs[1:]
                      if name is not None and not _shares_loopback(h, rh, name)})
        if far:
            problems.append(Problem("router.connect", f"{router_connect(h)} is a loopback "
                                    f"address, which {', '.join(far)} cannot reach; set the "
                                    f"router host's address"))
    problems += _peer_listeners(h, [name for _, name in refs[1:] if name is not None])
    open_groups = [k for k, g in enumerate(h.agents) if g.ids is None and g.count is None]
    for k in open_groups[1:]:
        problems.append(Problem(f"agents[{k}]", "only one group may take the remaining agents "
                                "(give ids or count)"))
    return problems


def _peer_listeners(h: HostsFile, service_hosts: list[str]) -> list[Problem]:
    """Peers on different machines must reach each other directly: a router does not
    forward between two peers (measured with zenoh 1.10: nothing arrived)."""
    one_machine = len(set(service_hosts)) == 1 or all(h.hosts[n].local for n in service_hosts)
    if h.mode != "peer" or one_machine:
        return []
    return [Problem(f"hosts.{n}.listen", "required in peer mode: an endpoint on an address "
                    "the other hosts reach, e.g. [tcp/10.0.0.5:0] (or use mode: client)")
            for n in sorted(set(service_hosts)) if not h.hosts[n].listen]


def _shares_loopback(h: HostsFile, router_host: str | None, other: str) -> bool:
    if router_host is None or other == router_host:
        return True  # an external router on loopback: the user's call
    return h.hosts[router_host].local and h.hosts[other].local


def open_listeners(h: HostsFile) -> list[str]:
    """Warnings for the sessions this deployment starts that listen beyond loopback with no
    zenoh config of their host (hence no access control): the router, and peers."""
    out = []
    if h.router.host is not None and not h.hosts[h.router.host].zenoh_config:
        listen = h.router.listen or (f"tcp/[::]:{h.router.port}",)
        out.append(unauthenticated_warning(listen, f"the router on {h.router.host}"))
    if h.mode == "peer":
        for name, host in sorted(h.hosts.items()):
            if not host.zenoh_config:
                out.append(unauthenticated_warning(host.listen, f"the peers on {name}"))
    return [w for w in out if w is not None]


def router_connect(h: HostsFile) -> str:
    """The endpoint every service (and tether-deploy itself) connects to."""
    if h.router.connect is not None:
        return h.router.connect
    assert h.router.host is not None
    address = h.hosts[h.router.host].reach_address(h.router.host)
    if address and ":" in address and not address.startswith("["):
        address = f"[{address}]"  # IPv6
    return f"tcp/{address}:{h.router.port}"


def check_against(h: HostsFile, agent_ids: tuple[str, ...], source: str) -> list[list[str]]:
    """Each group's agents in scenario order; HostsError if not every agent is placed once."""
    problems: list[Problem] = []
    known = set(agent_ids)
    owner: dict[str, str] = {}
    for k, g in enumerate(h.agents):
        for j, ident in enumerate(g.ids or ()):
            path = f"agents[{k}].ids[{j}]"
            if ident not in known:
                problems.append(Problem(path, f"no agent {ident!r} in the scenario"))
            elif ident in owner:
                problems.append(Problem(path, f"agent {ident!r} is placed twice (also at "
                                              f"{owner[ident]})"))
            else:
                owner[ident] = path
    rest = [a for a in agent_ids if a not in owner]
    groups: list[list[str]] = []
    for k, g in enumerate(h.agents):
        if g.ids is not None:
            groups.append([a for a in agent_ids if a in set(g.ids)])
        elif g.count is not None:
            if g.count > len(rest):
                problems.append(Problem(f"agents[{k}].count", f"{g.count} agents wanted, only "
                                        f"{len(rest)} left unplaced"))
            groups.append(rest[: g.count])
            rest = rest[g.count :]
        else:
            groups.append(rest)
            rest = []
    if rest and not problems:
        shown = ", ".join(rest[:10]) + (f" and {len(rest) - 10} more" if len(rest) > 10 else "")
        problems.append(Problem("agents", f"{len(rest)} agent(s) of the scenario are on no "
                                          f"host: {shown}"))
    if problems:
        raise HostsError(problems, source)
    return groups
