"""One place that builds a ``zenoh.Config``, from the flags zenoh's own tools use.

``-m/--mode``, ``-e/--connect``, ``-l/--listen``, ``-c/--config`` mean what they
mean in zenoh's examples. With none of them, the embedded default is a peer on
loopback with multicast scouting off: one machine needs no router, and a test
never talks to anything it did not start. Gossip scouting stays on, so peers
that connect to one listener learn of each other and form a mesh (a peer does
not forward between other peers).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field, replace
from typing import Any

MODES = ("peer", "client", "router")
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The zenoh flags, on every command that opens a session."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("-m", "--mode", choices=MODES, default=None,
                       help="zenoh session mode (default: peer)")
    group.add_argument("-e", "--connect", metavar="ENDPOINT", action="append", default=None,
                       help="endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable)")
    group.add_argument("-l", "--listen", metavar="ENDPOINT", action="append", default=None,
                       help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; "
                            f"default for peers: {LOOPBACK_ANY_PORT})")
    group.add_argument("-c", "--config", metavar="FILE", default=None,
                       help="zenoh JSON5 configuration file; the flags above override it")


@dataclass(frozen=True)
class ZenohOptions:
    """The zenoh flags as values, so that a parent can hand them to its children."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # key -> JSON value, inserted last

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohOptions:
        return cls(
            mode=args.mode,
            connect=tuple(args.connect or ()),
            listen=tuple(args.listen or ()),
            config=args.config,
        )

    def argv(self) -> list[str]:
        """The same options as command-line flags, for a child process."""
        out: list[str] = []
        if self.mode:
            out += ["-m", self.mode]
        for e in self.connect:
            out += ["-e", e]
        for e in self.listen:
            out += ["-l", e]
        if self.config:
            out += ["-c", self.config]
        return out

    def with_(self, **changes: Any) -> ZenohOptions:
        return replace(self, **changes)


def zenoh_config(options: ZenohOptions) -> Any:
    """A ``zenoh.Config``: the file (if any) or the embedded default, then the flags."""
    import zenoh

    if options.config is not None:
        conf = zenoh.Config.from_file(options.config)
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
    mode = options.mode or ("peer" if options.config is None else None)
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
    if options.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    elif options.config is None and mode == "peer":
        # zenoh's default peer listens on every interface; ours stays on loopback.
        conf.insert_json5("listen/endpoints", json.dumps([LOOPBACK_ANY_PORT]))
    if options.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    for key, value in options.extra.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def listen_endpoints(options: ZenohOptions, mode: str = "peer") -> list[str]:
    """Where a session of ``mode`` made from ``options`` listens, as zenoh will see it."""
    listen = json.loads(zenoh_config(options).get_json("listen/endpoints"))
    if isinstance(listen, dict):  # zenoh's per-mode form
        listen = listen.get(mode, [])
    return [str(e) for e in listen] if isinstance(listen, list) else [str(listen)]


def access_control_on(options: ZenohOptions) -> bool:
    """Whether the configuration enables zenoh's access control."""
    try:
        return bool(json.loads(zenoh_config(options).get_json("access_control/enabled")))
    except Exception:  # zenoh.ZError: no such key in this configuration
        return False


def fast_publisher(session: Any, key: str) -> Any:
    """A publisher for lock-step traffic: sent at once (express), never dropped (BLOCK)."""
    import zenoh

    return session.declare_publisher(
        key, express=True, congestion_control=zenoh.CongestionControl.BLOCK
    )


_session_opened = False


def open_session(options: ZenohOptions) -> Any:
    """``zenoh.open`` with our configuration; use it as ``with open_session(o) as session:``.

    It also remembers that this process has had a session: zenoh is not
    fork-safe once one has been opened (even if closed), see
    tether_orchestrator.starters.
    """
    import zenoh

    global _session_opened
    _session_opened = True
    return zenoh.open(zenoh_config(options))


def session_opened() -> bool:
    """Whether this process has ever opened a zenoh session."""
    return _session_opened
