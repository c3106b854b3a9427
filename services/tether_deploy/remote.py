"""What tether-deploy runs on each host: ``python -m tether_deploy.remote COMMAND DIR``.

Standard library only, so it starts fast. One directory per host and
deployment holds ``NAME.log`` and ``NAME.pid`` for each service.

- ``put FILE [--new-run]``: write stdin to FILE (parents made); with
  ``--new-run``, refuse if FILE's folder already holds a run's data;
- ``start DIR``: start the services listed as JSON on stdin (``[{"name", "argv"}]``),
  each detached (own session, stdin from /dev/null, output to DIR/NAME.log) so
  that it outlives the ssh connection; print ``{name: pid}``;
- ``status DIR``: print ``{name: {"pid", "alive", "log", "tail"}}``;
- ``stop DIR [--only NAME ...] [--keep NAME ...]``: SIGTERM, then SIGKILL after
  the grace period; print ``{name: what happened}``.

A pid file holds the pid and the process's start time (``/proc/PID/stat``), so
that a pid reused by another process after a reboot is never signalled.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

GRACE_S = 10.0
TAIL_LINES = 5


def start_time(pid: int) -> str | None:
    """The process's start time in clock ticks, or None if gone (or a zombie)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # the command name may contain spaces
    return None if fields[0] in ("Z", "X") else fields[19]


def read_pid(pid_file: Path) -> tuple[int, str] | None:
    try:
        pid, started = pid_file.read_text().split()
        return int(pid), started
    except (OSError, ValueError):
        return None


def alive(pid_file: Path) -> int | None:
    """The pid in ``pid_file`` if that very process still runs."""
    entry = read_pid(pid_file)
    if entry is None:
        return None
    return entry[0] if start_time(entry[0]) == entry[1] else None


def tail(log: Path, lines: int = TAIL_LINES) -> list[str]:
    try:
        text = log.read_bytes()[-8192:].decode("utf-8", errors="replace")
    except OSError:
        return []
    return [x for x in text.splitlines() if x.strip()][-lines:]


RUN_DATA = ("trajectory.npz", "metrics.json", "events.jsonl")


def put(path: Path, data: bytes, new_run: bool = False) -> dict[str, Any]:
    if new_run and any((path.parent / f).exists() for f in RUN_DATA):
        raise SystemExit(f"{path.parent} already holds a run; choose another --out")
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    part.write_bytes(data)
    part.replace(path)  # never a half-written scenario
    return {"written": str(path)}


def start(directory: Path, specs: list[dict[str, Any]]) -> dict[str, Any]:
    directory.mkdir(parents=True, exist_ok=True)
    running = {s["name"]: alive(directory / f"{s['name']}.pid") for s in specs}
    clash = {name: pid for name, pid in running.items() if pid is not None}
    if clash:
        raise SystemExit("already running: " + ", ".join(f"{n} (pid {p})"
                                                          for n, p in sorted(clash.items())))
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    pids = {}
    for spec in specs:
        name = spec["name"]
        with (directory / f"{name}.log").open("wb") as log:
            process = subprocess.Popen(spec["argv"], stdin=subprocess.DEVNULL, stdout=log,
                                       stderr=subprocess.STDOUT, env=env, cwd=directory,
                                       start_new_session=True)
        started = start_time(process.pid)
        (directory / f"{name}.pid").write_text(f"{process.pid} {started}\n")
        pids[name] = process.pid
    return pids


def status(directory: Path) -> dict[str, Any]:
    out = {}
    for pid_file in sorted(directory.glob("*.pid")):
        name = pid_file.stem
        entry = read_pid(pid_file)
        pid = alive(pid_file)
        log = directory / f"{name}.log"
        out[name] = {"pid": entry[0] if entry else None, "alive": pid is not None,
                     "log": str(log), "tail": [] if pid else tail(log)}
    return out


def stop(directory: Path, only: list[str], keep: list[str], grace: float) -> dict[str, Any]:
    files = [f for f in sorted(directory.glob("*.pid"))
             if (not only or f.stem in only) and f.stem not in keep]
    result: dict[str, str] = {}
    signalled: dict[Path, int] = {}
    for f in files:
        pid = alive(f)
        if pid is None:
            result[f.stem] = "not running"
            f.unlink(missing_ok=True)
            continue
        os.kill(pid, signal.SIGTERM)
        signalled[f] = pid
    end = time.monotonic() + grace
    while signalled and time.monotonic() < end:
        for f in [f for f in signalled if alive(f) is None]:
            result[f.stem] = f"stopped (pid {signalled.pop(f)})"
            f.unlink(missing_ok=True)
        time.sleep(0.05)  # polling other processes' exit: there is no wait() for non-children
    for f, pid in signalled.items():
        if alive(f) is not None:
            os.kill(pid, signal.SIGKILL)
            result[f.stem] = f"killed after {grace:g} s (pid {pid})"
        else:
            result[f.stem] = f"stopped (pid {pid})"
        f.unlink(missing_ok=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tether_deploy.remote")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("put", "start", "status", "stop"):
        p = sub.add_parser(name)
        p.add_argument("path", type=Path)
        if name == "put":
            p.add_argument("--new-run", action="store_true")
        if name == "stop":
            p.add_argument("--only", nargs="*", default=[])
            p.add_argument("--keep", nargs="*", default=[])
            p.add_argument("--grace", type=float, default=GRACE_S)
    args = parser.parse_args(argv)
    path: Path = args.path
    if args.command == "put":
        out = put(path, sys.stdin.buffer.read(), args.new_run)
    elif args.command == "start":
        out = start(path, json.loads(sys.stdin.read()))
    elif args.command == "status":
        out = status(path) if path.is_dir() else {}
    else:
        out = stop(path, args.only, args.keep, args.grace) if path.is_dir() else {}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
