"""The viewer modes: where a recording goes besides its .rrd file.

Every mode writes the file (a FileSink); the modes add one sink:

- ``none``: nothing else;
- ``serve``: a Rerun Relay (a gRPC server) in this process (RelayServerSink); it
  buffers the recording, so viewers attaching late still get it from the start;
- ``web``: the same relay plus Rerun's web viewer over HTTP, both on ``--viewer-bind``;
- ``connect``: push to a viewer that is already running (GrpcSink);
- ``spawn``: start a native viewer (``rerun --port P``), then push to it.

A viewer that cannot be reached or started is a warning, not a failure: the
recording still goes to the file, and the run goes on. The reachability checks
come first because Rerun itself would block 5 s on an unreachable GrpcSink, and
set_sinks raises on a server port that is taken (a port taken between the check
and the bind is caught there too; docs/dev-notes/rerun-0.47.md).
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tether_core.errors import ViewerUnavailable
from tether_recorder.options import ViewerOptions, check_grpc_url, port_free, reachable


def rerun_executable() -> str:
    """The ``rerun`` binary of the installed rerun-sdk, else the venv's ``rerun`` next to
    this interpreter, else the one on PATH.

    The venv's ``rerun`` is a Python script that runs the binary as a child and does
    not pass signals on; stopping it would leave the binary (a server) behind. So the
    binary it would run (rerun_cli/rerun, or $RERUN_CLI_PATH) is run directly.
    """
    import os
    import shutil

    override = os.environ.get("RERUN_CLI_PATH")
    if override and Path(override).exists():
        return override
    try:
        import rerun_cli  # type: ignore[import-untyped]

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if binary.exists():
            return str(binary)
    except ImportError:
        pass
    beside = Path(sys.executable).parent / "rerun"
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise ViewerUnavailable("the `rerun` command is not installed (pip install rerun-sdk)")
    return found


@dataclass
class Sinks:
    """The sinks a recording stream was given, and what to tell the user."""

    rec: Any
    rrd: Path
    options: ViewerOptions
    mode: str  # the mode in effect (``none`` after a fallback)
    messages: list[str] = field(default_factory=list)

    def close(self, say: Any = print) -> None:
        """Linger if asked, then flush and close every sink (the file gets its footer, also
        when SIGTERM or Ctrl-C ends the linger)."""
        try:
            if self.mode in ("serve", "web") and self.options.linger > 0:
                self.rec.flush()
                say(f"recorder: serving {self.options.linger:g} s more for late viewers "
                    "(Ctrl-C ends it)")
                end = time.monotonic() + self.options.linger
                while time.monotonic() < end:
                    time.sleep(min(0.2, max(0.0, end - time.monotonic())))  # a wait, not a sync
        finally:
            self.rec.disconnect()


def open_sinks(rec: Any, rrd: Path, options: ViewerOptions, log_dir: Path | None = None,
               ) -> Sinks:
    """Give ``rec`` its sinks for ``options``; a viewer that fails falls back to the file."""
    import rerun as rr

    rrd.parent.mkdir(parents=True, exist_ok=True)
    sinks = Sinks(rec, rrd, options, options.mode)
    try:
        extra = _viewer_sink(options, log_dir or rrd.parent)
        if options.mode == "web":  # HTTP only, no sink: first, so that its failure costs nothing
            rr.serve_web_viewer(bind_ip=options.bind, web_port=options.web_port,
                                open_browser=False, connect_to=options.grpc_url)
        if extra is not None:
            rec.set_sinks(rr.FileSink(str(rrd)), extra)
    # RuntimeError: a port taken since the check (rerun raises when it cannot listen; the
    # stream keeps what it buffered for the next set_sinks).
    except (ViewerUnavailable, RuntimeError) as exc:
        sinks.mode = "none"
        sinks.messages.append(f"recorder: viewer mode {options.mode!r} unavailable: {exc}. "
                              f"Recording to {rrd} only.")
        extra = None
    if extra is None:
        rec.set_sinks(rr.FileSink(str(rrd)))
    announce = options.announce() if sinks.mode == options.mode else None
    if announce:
        sinks.messages.append(announce)
    return sinks


def _viewer_sink(options: ViewerOptions, log_dir: Path) -> Any:
    import rerun as rr

    mode = options.mode
    if mode == "none":
        return None
    if mode in ("serve", "web"):
        if not port_free(options.bind, options.port):
            raise ViewerUnavailable(f"gRPC port {options.port} on {options.bind} is in use "
                                    "(choose another with --viewer-port)")
        if mode == "web" and not port_free(options.bind, options.web_port):
            raise ViewerUnavailable(f"web port {options.web_port} on {options.bind} is in use "
                                    "(choose another with --web-port)")
        return rr.RelayServerSink(bind_ip=options.bind, port=options.port)
    if mode == "connect":
        assert options.url is not None
        host, port = check_grpc_url(options.url)
        if not reachable(host, port):
            raise ViewerUnavailable(f"no viewer answers at {options.url}")
        return rr.GrpcSink(options.url)
    if mode == "spawn":
        return rr.GrpcSink(spawn_viewer(options.port, log_dir))
    raise ViewerUnavailable(f"unknown mode {mode!r}")


def spawn_viewer(port: int, log_dir: Path, timeout: float = 15.0) -> str:
    """A native viewer listening on ``port`` (reusing one already there); its URL.

    The viewer runs in its own session and outlives the run: it is the user's
    window. Without a display it exits at once; the error names why.
    """
    url = f"rerun+http://127.0.0.1:{port}/relay"
    if reachable("127.0.0.1", port, timeout=0.5):
        return url
    log_dir.mkdir(parents=True, exist_ok=True)
    log = log_dir / "viewer.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [rerun_executable(), "--port", str(port), "--expect-data-soon"],
            stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if process.poll() is not None:
            raise ViewerUnavailable(f"the native viewer exited ({process.returncode}): "
                                    f"{_last_error(log)}; without a display use --viewer web "
                                    "or --viewer serve")
        if reachable("127.0.0.1", port, timeout=0.2):
            return url
        time.sleep(0.1)  # polling the viewer's port until it listens, with a deadline
    process.kill()
    process.wait()
    raise ViewerUnavailable(f"the native viewer did not listen on port {port} within "
                            f"{timeout:g} s (see {log})")


def _last_error(log: Path) -> str:
    """The most telling line of a viewer's log (an ERROR or panic line, else the last)."""
    import re

    try:
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return "no log"
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", x).strip() for x in lines if x.strip()]
    for line in reversed(lines):
        if "ERROR" in line or "panicked" in line or "Error" in line:
            return line[-300:]
    return lines[-1][-300:] if lines else "no output"
