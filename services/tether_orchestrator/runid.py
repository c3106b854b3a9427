"""A run's identity and its outside agents: run ids (made, checked, claimed on this
machine) and what agents that join from outside the run's processes need
(`tether run --external IDS --run RUN`, docs/agents.md)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import secrets
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from tether_bus import keys
from tether_bus.config import ZenohOptions
from tether_core.errors import RunIdInUse
from tether_schemas.faults import KillAgent, StallAgent

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


def new_run_id(name: str) -> str:
    """Unique per run, safe in a key expression."""
    return f"{name.replace('.', '_')}-{secrets.token_hex(4)}"


# A run id is one chunk of a key expression (every key is ``tether/{run}/...``): no '/',
# and none of zenoh's wildcard or reserved characters ('*', '$', '#', '?', '@').
RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,100}")


def run_id_problem(run_id: str) -> str:
    """Why ``run_id`` cannot be a run id, or ''."""
    if RUN_ID.fullmatch(run_id):
        return ""
    return ("a run id is one key chunk of 1 to 100 letters, digits, '_', '-' and '.' "
            f"(it is the second part of every key, tether/RUN/...); got {run_id!r}")


@contextlib.contextmanager
def claim_run_id(run_id: str, directory: Path | None = None) -> Iterator[None]:
    """Hold ``run_id`` for this machine's user while the block runs; RunIdInUse if another
    process holds it. Two runs with one id on one zenoh network would share every key
    (each agent would get both worlds' readings); a default run is a network of its own
    on loopback, but with -e/-c two runs may meet on one router, so a chosen id is
    claimed either way. An flock on a file in the temporary directory: the kernel drops
    it when its holder dies, so a crashed run leaves no stale claim (only a small file).
    Runs on other machines, or of other users, are not seen (docs/agents.md)."""
    where = directory or Path(tempfile.gettempdir()) / f"tether-run-ids-{os.getuid()}"
    where.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = where / f"{run_id}.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 200).decode(errors="replace").strip()
            os.close(fd)
            raise RunIdInUse(
                f"--run {run_id}: another run on this machine has this run id"
                f"{f' (process {holder})' if holder else ''}; two runs with one id would "
                "share every key. Choose another id, or wait for that run to end.") from None
        try:  # the holder before us may have removed the file after we opened it
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)  # still locked: whoever opens it now sees it is gone, and retries
        os.close(fd)


def outside_problems(scenario: Scenario, external: Collection[str]) -> list[str]:
    """Why these agents cannot be outside agents of ``scenario`` (one line each), or []."""
    problems = []
    unknown = [a for a in external if a not in scenario.agent_ids]
    if unknown:
        ids = scenario.agent_ids
        listed = ", ".join(ids[:40]) + (f" and {len(ids) - 40} more" if len(ids) > 40 else "")
        problems.append(f"--external: {', '.join(unknown)} not an agent of scenario "
                        f"{scenario.name}; its agents are {listed}")
    for k, fault in enumerate(scenario.faults):
        if isinstance(fault, KillAgent | StallAgent) and fault.agent in external:
            problems.append(
                f"faults[{k}].agent: {fault.kind} of {fault.agent}, an outside agent "
                "(--external): the orchestrator cannot signal a process it did not start")
    return problems


def reach_line(run_id: str, options: ZenohOptions, secure_dir: Path | None,
               paused: bool = False) -> str:
    """How an operator reaches the run (`tether ctl`): one line, printed even with -q.
    ``options``: those the run's own sessions connect with; ``secure_dir``: the run
    directory of a --secure run (its operator credential)."""
    if secure_dir is not None:
        how = f"-c {secure_dir / 'secrets' / 'operator.json5'}"
    elif options.connect:
        how = " ".join(f"-e {e}" for e in options.connect)
        how += f" -m {options.mode}" if options.mode else ""
    else:
        how = f"-c {options.config}"
    if paused:
        return (f"Run {run_id} is paused at tick 0; step or resume it: tether ctl {run_id} "
                f"step 1 {how}")
    return f"Run {run_id}; pause, step or stop it: tether ctl {run_id} status {how}"


def outside_agent_notes(run_id: str, external: Collection[str],
                        options: ZenohOptions) -> list[str]:
    """What an outside agent needs to join the run, one item a line (printed even with
    -q: it is not progress). ``options``: those of the run's own agent processes."""
    lines = [f"Outside agents: this run waits for {', '.join(external)} to join "
             "(how to write one: docs/agents.md).",
             f"run id: {run_id}"]
    endpoints = list(options.connect)
    if endpoints:
        lines += [f"endpoint: {e}" for e in endpoints]
    else:  # -c FILE without -e: the file says where the run's sessions connect
        lines.append(f"endpoint: as in the zenoh configuration {options.config} "
                     "(connect where it connects)")
    if options.mode:
        lines.append(f"zenoh mode of the run's agents: {options.mode}")
    for a in external:
        lines += [f"agent {a} sensor key (subscribe): {keys.sensor(run_id, a)}",
                  f"agent {a} command key (publish): {keys.command(run_id, a)}",
                  f"agent {a} liveliness token (declare last): "
                  f"{keys.alive(run_id, 'agent', a)}"]
    lines.append(f"events key (the run ends with the world's run_stop): "
                 f"{keys.events(run_id)}")
    return lines
