"""`tether view DIR`: open a finished run's recording in the Rerun viewer (or, with
``--foxglove``, serve the run's data to the Foxglove app: tether_recorder.foxglove.playback).

The native viewer (``rerun DIR/recording.rrd``, the venv's ``rerun``) needs a
display and a GPU (or software GL). Where it cannot open, this says so and
points to ``--web``: serve Rerun's web viewer for the file and open the printed
URL in any browser, on this machine or (with --bind) another.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import urllib.parse
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
# What the native viewer prints when it cannot open a window or a GPU context.
NO_DISPLAY_SIGNS = ("WAYLAND_DISPLAY", "DISPLAY", "Failed to get render context",
                    "failed to create window", "No such device", "XOpenDisplay")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, metavar="DIR",
                        help="a run directory (with recording.rrd), or an .rrd file")
    parser.add_argument("--web", action="store_true",
                        help="serve Rerun's web viewer for the recording and print its URL "
                             "(for machines without a display; Ctrl-C stops it)")
    parser.add_argument("--web-port", type=int, default=9090, metavar="PORT",
                        help="HTTP port of the web viewer (default 9090)")
    parser.add_argument("--viewer-port", type=int, default=9877, metavar="PORT",
                        help="gRPC port that serves the recording to the web viewer "
                             "(default 9877)")
    parser.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                        help="address of the gRPC server (or of the Foxglove server; "
                             "default 127.0.0.1; 0.0.0.0 for browsers on other machines)")
    parser.add_argument("--foxglove", action="store_true",
                        help="serve the finished run DIR to the Foxglove app over WebSocket "
                             "instead (play, pause, seek; Ctrl-C stops it)")
    parser.add_argument("--foxglove-port", type=int, default=8765, metavar="PORT",
                        help="--foxglove: the WebSocket port (default 8765)")


def recording_of(path: Path) -> Path | None:
    """The .rrd of a run directory (or the file itself), if it exists."""
    rrd = path if path.suffix == ".rrd" else path / "recording.rrd"
    return rrd if rrd.is_file() else None


def main(args: argparse.Namespace) -> int:
    """0 when the viewer ran, 2 when the directory or its recording is missing, 1 otherwise."""
    from tether_core.errors import ViewerUnavailable
    from tether_recorder.viewer import rerun_executable

    if not args.run.exists():
        print(f"tether view: {args.run} does not exist", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.foxglove:
        return _serve_foxglove(args)
    rrd = recording_of(args.run)
    if rrd is None:
        print(f"tether view: no recording.rrd in {args.run} (was it run with --no-recorder? "
              f"`tether recorder --from-run {args.run}` makes one)", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        rerun = rerun_executable()
    except ViewerUnavailable as exc:
        print(f"tether view: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if args.web:
        return _serve_web(rerun, rrd, args)
    return _native(rerun, rrd)


def _serve_foxglove(args: argparse.Namespace) -> int:
    """The run directory (not its .rrd) to Foxglove: tether_recorder.foxglove.playback."""
    from tether_core.errors import RunDirectoryError, ViewerUnavailable
    from tether_recorder.foxglove import require_sdk
    from tether_world.runread import read_run

    try:
        run = read_run(args.run)
    except RunDirectoryError as exc:
        print(f"tether view: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        require_sdk()
        from tether_recorder.foxglove.playback import serve

        serve(run, args.bind, args.foxglove_port, say=lambda text: print(text, flush=True))
    except ViewerUnavailable as exc:
        print(f"tether view: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _native(rerun: str, rrd: Path) -> int:
    """Run the native viewer on the file until the user closes it."""
    try:
        result = subprocess.run([rerun, str(rrd)], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                errors="replace", check=False)
    except KeyboardInterrupt:
        return EXIT_OK
    if result.returncode == 0:
        return EXIT_OK
    tail = _clean(result.stderr)
    where = rrd.parent if rrd.name == "recording.rrd" else rrd
    if any(sign in result.stderr for sign in NO_DISPLAY_SIGNS) or not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("tether view: the native Rerun viewer cannot open here: no display "
              f"(rerun said: {tail}).\nUse `tether view {where} --web` "
              "and open the printed URL in a browser.", file=sys.stderr)
    else:
        print(f"tether view: the Rerun viewer failed ({result.returncode}): {tail}",
              file=sys.stderr)
    return EXIT_FAILED


def _serve_web(rerun: str, rrd: Path, args: argparse.Namespace) -> int:
    """`rerun --serve-web FILE`: the file over gRPC, the web viewer over HTTP."""
    grpc = f"rerun+http://{'127.0.0.1' if args.bind in ('0.0.0.0', '::') else args.bind}:" \
           f"{args.viewer_port}/relay"
    url = f"http://127.0.0.1:{args.web_port}/?url={urllib.parse.quote(grpc, safe='')}"
    print(f"Rerun web viewer for {rrd}:\n  {url}\n(Ctrl-C stops it)", flush=True)
    from tether_bus.process import exit_on_sigterm

    exit_on_sigterm()  # SIGTERM unwinds to the finally below, which stops the server
    process = subprocess.Popen(
        [rerun, "--serve-web", "--bind", args.bind, "--port", str(args.viewer_port),
         "--web-viewer-port", str(args.web_port), str(rrd)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, errors="replace")
    try:
        _, stderr = process.communicate()
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(10)
    if process.returncode != 0:
        print(f"tether view: the web viewer stopped ({process.returncode}): {_clean(stderr)}",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _clean(text: str) -> str:
    """The last meaningful line of rerun's log output, without colour codes."""
    import re

    lines = [re.sub(r"\x1b\[[0-9;]*m", "", x).strip() for x in text.splitlines()]
    lines = [x for x in lines if x and "Telemetry" not in x]
    errors = [x for x in lines if "ERROR" in x or "Error" in x or "panicked" in x]
    return (errors or lines or ["no output"])[-1][-400:]
