"""The one-screen summary printed at the end of `tether run`, and the progress bar."""

from __future__ import annotations

import shutil
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeRemainingColumn
from rich.table import Table

from tether_orchestrator.inprocess import Progress as ProgressFn


@contextmanager
def progress_bar(label: str, enabled: bool) -> Iterator[ProgressFn | None]:
    """A tick progress bar on stderr when it is a terminal; nothing otherwise.

    The bar (and rich's refresh thread) starts at the first update, so that the
    orchestrator can still fork its children before it (forking needs one thread).
    """
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("tick {task.completed:.0f}/{task.total:.0f}"),
        TimeRemainingColumn(),
    )
    bar = Progress(*columns, console=Console(stderr=True), transient=True)
    task: TaskID | None = None

    def update(tick: int, total: int, note: str = "") -> None:
        nonlocal task
        if task is None:
            task = bar.add_task(label, total=total)
            bar.start()
        bar.update(task, completed=tick, total=total,
                   description=f"{label} ({note})" if note else label)

    try:
        yield update
    finally:
        if task is not None:
            bar.stop()


def _fmt(value: Any, unit: str = "", digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g}{unit}"
    return f"{value}{unit}"


def print_summary(metrics: dict[str, Any], out: Path, console: Console | None = None,
                  foxglove: str | None = None) -> None:
    """What a user needs to know about the run, on one screen. ``foxglove``: the URL the
    run was served at live (--viewer foxglove)."""
    console = console or Console()
    table = Table(title=f"{metrics['scenario']} ({metrics['mode']}, {metrics['status']})",
                  show_header=False)
    table.add_column(style="bold")
    table.add_column()
    rows = [
        ("agents", _fmt(metrics["agents"])),
        ("ticks", f"{metrics['ticks']} ({_fmt(metrics['sim_time'], ' s')} simulated)"),
        ("wall time", f"{_fmt(metrics['wall_time_s'], ' s', 3)} "
                      f"({_fmt(metrics['ticks_per_s'], ' ticks/s', 4)})"),
        ("Fiedler value min", _fmt(metrics["fiedler_min"])),
        ("connected throughout", _fmt(metrics["connected_throughout"])),
        ("edges broken", _fmt(metrics["edges_broken"])),
        ("min pair distance", _fmt(metrics["min_pair_distance"], " m")),
        ("min obstacle distance", _fmt(metrics["min_obstacle_distance"], " m")),
        ("min boundary distance", _fmt(metrics["min_boundary_distance"], " m")),
    ]
    if "final_error" in metrics:  # a free task has no goal, so no error
        rows += [
            ("final error",
             f"{_fmt(metrics['final_error'])} (tolerance {_fmt(metrics['tolerance'])})"),
            ("converged", _fmt(metrics["converged"])
             + (f" (from t = {_fmt(metrics['convergence_time'], ' s')})"
                if metrics["convergence_time"] is not None else "")),
        ]
    if metrics.get("controller_errors"):
        rows.append(("controller errors", _fmt(metrics["controller_errors"])))
    if "final_heading_error" in metrics:
        rows.append(("final heading error", _fmt(metrics["final_heading_error"], " rad")))
    if metrics.get("missed_deadlines"):
        rows.append(("missed deadlines", _fmt(metrics["missed_deadlines"])))
    for key, value in rows:
        table.add_row(key, value)
    console.print(table)
    console.print(f"Run directory: {out}", soft_wrap=True, markup=False, highlight=False)
    rrd = out / "recording.rrd"
    if rrd.exists():
        tether = _command("tether")
        # Commands to copy: never wrapped at the terminal's width, never marked up.
        for line in (f"Open it in the Rerun viewer: {tether} view {out}",
                     f"No display: {tether} view {out} --web"):
            console.print(line, soft_wrap=True, markup=False, highlight=False)
    if foxglove is not None:
        from tether_recorder.foxglove import announce

        tether = _command("tether")
        for line in (f"{announce(foxglove)} (live during the run)",
                     f"Again, with play, pause and seek: {tether} view {out} --foxglove "
                     "(then open the URL it prints the same way); as a file: "
                     f"{tether} export {out} --format mcap"):
            console.print(line, soft_wrap=True, markup=False, highlight=False)


def _command(name: str) -> str:
    """``name`` if the shell finds it, else its path beside this interpreter (an
    un-activated venv)."""
    if shutil.which(name):
        return name
    beside = Path(sys.executable).parent / name
    return str(beside) if beside.exists() else name
