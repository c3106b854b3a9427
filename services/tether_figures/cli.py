"""`tether plot DIR` and `tether field SCENARIO --agent ID`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from tether_recorder.options import ViewerOptions, add_viewer_arguments

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _fail(command: str, message: str) -> int:
    print(f"tether {command}: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


# -- plot -------------------------------------------------------------------------------


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, metavar="DIR", help="a finished run directory")
    parser.add_argument("--out", type=Path, default=None, metavar="FOLDER",
                        help="where to write the PNGs (default: DIR/figures)")
    parser.add_argument("--dpi", type=int, default=150, help="resolution (default 150)")


def plot_main(args: argparse.Namespace) -> int:
    """Writes initial, final, error, fiedler, distances and trajectories .png."""
    from tether_core.errors import TetherError
    from tether_figures.plot import plot_run

    if args.dpi < 10:
        return _fail("plot", f"--dpi: expected at least 10, got {args.dpi}")
    try:
        paths = plot_run(args.run, args.out, args.dpi)
    except TetherError as exc:
        return _fail("plot", str(exc))
    for path in paths:
        print(path)
    return EXIT_OK


# -- field ------------------------------------------------------------------------------


def add_field_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file (or a run's scenario.json)")
    parser.add_argument("--agent", required=True, metavar="ID", help="whose phi_i to draw")
    parser.add_argument("--run", type=Path, default=None, metavar="DIR",
                        help="take everyone's pose from this run directory's trajectory.npz "
                             "(default: the scenario's start)")
    parser.add_argument("--at", type=int, default=None, metavar="TICK",
                        help="the tick of --run to use (default: its last)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="PNG to write (default: runs/field-SCENARIO-ID.png, or "
                             "DIR/figures/field-ID-tTICK.png with --run); the Rerun "
                             "recording goes next to it as .rrd")
    parser.add_argument("--resolution", type=int, default=200, metavar="N",
                        help="grid points per side (default 200)")
    parser.add_argument("--no-flow", action="store_true", help="no flow lines of -grad phi")
    parser.add_argument("--full", action="store_true",
                        help="the whole workspace (default for formation agents: the square "
                             "around its formation neighbours, where phi_i < 1 can be)")
    add_viewer_arguments(parser)


def field_main(args: argparse.Namespace) -> int:
    from tether_core.errors import TetherError
    from tether_schemas.loading import load_scenario

    try:
        viewer = ViewerOptions.from_args(args)
        scenario = load_scenario(args.scenario)
    except (ValueError, TetherError) as exc:
        return _fail("field", str(exc))
    if scenario.task.kind not in ("formation", "rendezvous"):
        return _fail("field", f"{args.scenario}: task.kind {scenario.task.kind}: the field is the "
                              "paper's navigation function, of formation and rendezvous tasks")
    if args.agent not in scenario.agent_ids:
        return _fail("field", f"--agent {args.agent}: not an agent of {scenario.name} "
                              f"(agents: {', '.join(scenario.agent_ids[:10])}"
                              f"{', ...' if len(scenario.agent_ids) > 10 else ''})")
    if not 10 <= args.resolution <= 2000:
        return _fail("field", f"--resolution: expected 10..2000, got {args.resolution}")
    if args.at is not None and args.run is None and args.at != 0:
        return _fail("field", "--at needs --run DIR (without a run, the field is at the start)")
    try:
        tick, pose = _pose(scenario, args.run, args.at)
    except TetherError as exc:
        return _fail("field", str(exc))
    out = args.out or (args.run / "figures" / f"field-{args.agent}-t{tick}.png"
                       if args.run is not None
                       else Path("runs") / f"field-{scenario.name}-{args.agent}.png")
    return _draw(scenario, args, viewer, tick, pose, out)


def _pose(scenario, run_dir: Path | None, at: int | None) -> tuple[int, np.ndarray]:  # type: ignore[no-untyped-def]
    from tether_core.errors import RunDirectoryError, UsageError
    from tether_world.runread import read_run

    if run_dir is None:
        return 0, scenario.starts_array()
    run = read_run(run_dir)
    if run.agent_ids != scenario.agent_ids:
        raise RunDirectoryError(f"--run {run_dir}: its agents are not the scenario's.")
    last = run.states - 1
    tick = last if at is None else at
    if not 0 <= tick <= last:
        raise UsageError(f"--at {tick}: the run has ticks 0..{last}")
    return tick, np.asarray(run.pose[tick], dtype=np.float64)


def _draw(scenario, args: argparse.Namespace, viewer: ViewerOptions, tick: int,  # type: ignore[no-untyped-def]
          pose: np.ndarray, out: Path) -> int:
    from tether_figures.field import compute_field, log_rerun, render_png
    from tether_recorder.service import new_recording
    from tether_recorder.viewer import open_sinks

    field = compute_field(scenario, args.agent, pose, tick, args.resolution, args.full)
    print(render_png(field, out, flow=not args.no_flow))
    rec, _ = new_recording(f"field-{scenario.name}-{args.agent}-t{tick}", field.scene)
    rrd = out.with_suffix(".rrd")
    sinks = open_sinks(rec, rrd, viewer, out.parent)
    for line in sinks.messages:
        print(line)
    try:
        import rerun.blueprint as rrb

        r = field.scene.workspace_radius * 1.05
        rec.send_blueprint(rrb.Blueprint(rrb.Spatial2DView(
            origin="/world", name=f"φ_{args.agent}",
            visual_bounds=rrb.VisualBounds2D(x_range=[-r, r], y_range=[-r, r]))))
        log_rerun(field, rec)
    finally:
        sinks.close()
    print(rrd)
    return EXIT_OK
