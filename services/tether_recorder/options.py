"""The viewer flags, shared by `tether recorder`, `tether run` and `tether field`.

Kept free of rerun imports: `tether run --help` and the orchestrator's parent
process must not load Rerun (the parent forks its children, see
tether_orchestrator.starters).
"""

from __future__ import annotations

import argparse
import socket
import urllib.parse
from dataclasses import dataclass

MODES = ("none", "spawn", "serve", "web", "connect")
DEFAULT_GRPC_PORT = 9876  # Rerun's own default: `rerun --connect` with no URL finds it
DEFAULT_WEB_PORT = 9090  # Rerun's default web viewer port
# `--viewer foxglove` (tether run, tether recorder): Foxglove's WebSocket server in the
# recorder instead of a Rerun viewer; the .rrd is written as in mode none.
FOXGLOVE = "foxglove"
DEFAULT_FOXGLOVE_PORT = 8765  # the Foxglove app's default

MODE_HELP = (
    "none: only save the .rrd (default); spawn: start a native Rerun viewer on this machine "
    "(needs a display); serve: serve gRPC so any number of viewers attach live with "
    "`rerun --connect URL` (the URL is printed); web: serve Rerun's web viewer too and print "
    "its http URL; connect: stream into a viewer that is already running (see --connect-viewer)"
)
FOXGLOVE_HELP = ("; foxglove: serve the run live to the Foxglove app over WebSocket "
                 "(--foxglove-port; the .rrd is written too)")


@dataclass(frozen=True)
class ViewerOptions:
    """Where the recording goes besides the file. Ports are fixed numbers so that the
    orchestrator can print the URL the recorder will serve (0 is not allowed)."""

    mode: str = "none"
    url: str | None = None  # mode "connect": the viewer's gRPC URL
    bind: str = "127.0.0.1"
    port: int = DEFAULT_GRPC_PORT
    web_port: int = DEFAULT_WEB_PORT
    linger: float = 0.0  # serve/web/foxglove: keep serving this long after the run
    foxglove: bool = False  # --viewer foxglove (then mode is none)
    foxglove_port: int = DEFAULT_FOXGLOVE_PORT

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ViewerOptions:
        """From parsed flags; raises ValueError with a one-line message on bad input."""
        mode = args.viewer
        url = args.connect_viewer
        if url is not None:
            if mode not in (None, "connect"):
                raise ValueError(f"--connect-viewer goes with --viewer connect, not {mode}")
            mode = "connect"
            check_grpc_url(url)
        mode = mode or "none"
        foxglove = mode == FOXGLOVE
        if foxglove:
            mode = "none"
            _check_foxglove_sdk()
        if mode == "connect" and url is None:
            raise ValueError("--viewer connect needs --connect-viewer URL "
                             "(e.g. rerun+http://127.0.0.1:9876/relay)")
        if args.linger < 0:
            raise ValueError(f"--linger: expected seconds >= 0, got {args.linger:g}")
        serving = mode in ("serve", "web")
        port = _port("--viewer-port", args.viewer_port, DEFAULT_GRPC_PORT, args.viewer_bind,
                     serving)
        web_port = _port("--web-port", args.web_port, DEFAULT_WEB_PORT, args.viewer_bind,
                         mode == "web")
        foxglove_port = _port("--foxglove-port", getattr(args, "foxglove_port", None),
                              DEFAULT_FOXGLOVE_PORT, args.viewer_bind, foxglove)
        return cls(mode, url, args.viewer_bind, port, web_port, args.linger, foxglove,
                   foxglove_port)

    def argv(self) -> list[str]:
        """The same options as flags, for a recorder child process."""
        out = ["--viewer", FOXGLOVE if self.foxglove else self.mode, "--viewer-bind", self.bind,
               "--viewer-port", str(self.port), "--web-port", str(self.web_port),
               "--linger", repr(self.linger)]
        if self.url is not None:
            out += ["--connect-viewer", self.url]
        if self.foxglove:
            out += ["--foxglove-port", str(self.foxglove_port)]
        return out

    @property
    def grpc_url(self) -> str:
        """The URL viewers attach to in serve/web mode."""
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind
        return f"rerun+http://{host}:{self.port}/relay"

    @property
    def web_url(self) -> str:
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind
        return f"http://{host}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    @property
    def foxglove_url(self) -> str:
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind
        return f"ws://{host}:{self.foxglove_port}"

    def announce(self) -> str | None:
        """What a user must be told to reach the viewer (None when nothing to do)."""
        if self.foxglove:
            from tether_recorder.foxglove import announce

            return announce(self.foxglove_url)
        if self.mode == "serve":
            return f"Rerun: attach viewers with: rerun --connect {self.grpc_url}"
        if self.mode == "web":
            return f"Rerun web viewer: {self.web_url}"
        return None


def _port(flag: str, given: int | None, default: int, bind: str, check: bool) -> int:
    """The port to serve on: as given (it must be free), else the default, else any free one."""
    if given is not None:
        if not 0 < given < 65536:
            raise ValueError(f"{flag}: expected a port in 1..65535, got {given}")
        if check and not port_free(bind, given):
            raise ValueError(f"{flag} {given}: the port is in use on {bind}")
        return given
    if not check or port_free(bind, default):
        return default
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


def _check_foxglove_sdk() -> None:
    from tether_recorder.foxglove import SDK_MISSING, sdk_available

    if not sdk_available():
        raise ValueError(f"--viewer foxglove: {SDK_MISSING}")


def add_viewer_arguments(parser: argparse.ArgumentParser, foxglove: bool = False) -> None:
    """The viewer flags; ``foxglove``: also ``--viewer foxglove`` and ``--foxglove-port``
    (the commands that record a run)."""
    group = parser.add_argument_group("viewer")
    group.add_argument("--viewer", choices=(*MODES, FOXGLOVE) if foxglove else MODES,
                       default=None, help=MODE_HELP + (FOXGLOVE_HELP if foxglove else ""))
    if foxglove:
        group.add_argument("--foxglove-port", type=int, default=None, metavar="PORT",
                           help="--viewer foxglove: the WebSocket port (default "
                                f"{DEFAULT_FOXGLOVE_PORT}, or a free one if that is taken)")
    group.add_argument("--connect-viewer", metavar="URL", default=None,
                       help="gRPC URL of a running viewer (implies --viewer connect), "
                            "e.g. rerun+http://127.0.0.1:9876/relay")
    group.add_argument("--viewer-port", type=int, default=None, metavar="PORT",
                       help=f"gRPC port for serve, web and spawn (default {DEFAULT_GRPC_PORT}, "
                            "or a free one if that is taken)")
    group.add_argument("--web-port", type=int, default=None, metavar="PORT",
                       help=f"HTTP port of the web viewer (default {DEFAULT_WEB_PORT}, or a "
                            "free one; bound on --viewer-bind)")
    group.add_argument("--viewer-bind", default="127.0.0.1", metavar="ADDR",
                       help="address the gRPC server, the web viewer and the Foxglove "
                            "server bind (default 127.0.0.1; 0.0.0.0 lets other machines "
                            "attach)")
    group.add_argument("--linger", type=float, default=0.0, metavar="S",
                       help="serve/web/foxglove: keep serving S seconds after the run so that late "
                            "viewers still get all of it (default 0; Ctrl-C ends it)")


def check_grpc_url(url: str) -> tuple[str, int]:
    """(host, port) of a viewer URL like rerun+http://HOST:PORT/relay; ValueError if not one."""
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise ValueError(f"not a Rerun gRPC URL: {url!r} (expected rerun+http://HOST:PORT/relay)")
    try:
        port = parsed.port or DEFAULT_GRPC_PORT
    except ValueError:
        raise ValueError(f"not a Rerun gRPC URL: {url!r} (bad port)") from None
    return parsed.hostname, port


def port_free(bind: str, port: int) -> bool:
    """Whether ``port`` can be bound on ``bind`` right now."""
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError:
            return False
    return True


def reachable(host: str, port: int, timeout: float = 1.0) -> bool:
    """Whether something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False
