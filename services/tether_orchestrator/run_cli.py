"""`tether run SCENARIO`: validate, run (distributed by default), write the run directory."""

from __future__ import annotations

import argparse
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from rich.console import Console

from tether_bus.config import ZenohOptions, add_zenoh_arguments
from tether_core.errors import SimulationError, TetherError
from tether_orchestrator.summary import print_summary, progress_bar
from tether_recorder.options import ViewerOptions, add_viewer_arguments
from tether_world.rundir import RunDirectory
from tether_world.simulation import RunOutcome

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of `tether run`."""
    parser.epilog = (
        "exit codes: 0 every tick ran, or an operator stopped the run (tether ctl RUN stop); "
        "1 the run failed; 2 bad input (nothing started); 130 Ctrl-C, 143 SIGTERM (the run "
        "directory records every tick up to then)")
    parser.add_argument("scenario", type=Path, help="scenario file (YAML or JSON)")
    parser.add_argument(
        "--out", type=Path, default=None,
        help="run directory to write (default: runs/NAME-YYYYmmdd-HHMMSS)",
    )
    parser.add_argument(
        "--inprocess", action="store_true",
        help="run world and agents in this process with no bus (the reference run)",
    )
    parser.add_argument(
        "--agents-per-process", type=int, default=1, metavar="N",
        help="agents per agent process; N > 1 starts agent hosts (default 1)",
    )
    parser.add_argument(
        "--startup-timeout", type=float, default=30.0, metavar="S",
        help="seconds to wait for every service's liveliness token (default 30)",
    )
    parser.add_argument(
        "--attach", action="store_true",
        help="drive services already running (started by hand or by deploy/tether-deploy with "
             "--run RUN) instead of starting them; the run directory is the world's --out",
    )
    parser.add_argument("--run", metavar="RUN", default=None,
                        help="the run id: the RUN of every key tether/RUN/... (default: the "
                             "scenario's name and 8 random hex digits); with --attach, the "
                             "id the services were started with. One key chunk: letters, "
                             "digits, '_', '-', '.'")
    parser.add_argument(
        "--external", metavar="IDS", action="append", default=None,
        help="agents started elsewhere (robots, programs in any language: docs/agents.md), "
             "comma-separated, e.g. u0,u3: their processes are not started, the run waits "
             "for their liveliness tokens like the others; what they need to join (run id, "
             "endpoint, keys) is printed before the wait",
    )
    parser.add_argument(
        "--paused", action="store_true",
        help="start with the clock held at tick 0 (state 0 and its readings published): "
             "step it with `tether ctl RUN step N`, go on with `tether ctl RUN resume` "
             "(docs/debugging.md; distributed runs only)")
    parser.add_argument("--expect-recorder", action="store_true",
                        help="with --attach: also wait for the recorder's liveliness token")
    parser.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    parser.add_argument(
        "--no-recorder", action="store_true",
        help="no Rerun recording (by default the recorder service writes DIR/recording.rrd; "
             "in-process runs get theirs from the run's data after the run)",
    )
    parser.add_argument(
        "--secure", action="store_true",
        help="start a router for the run that authenticates every process (user and password "
             "made for the run) and enforces access rules: each agent may publish only its own "
             "command and read only its own sensor (not with --inprocess, --attach or the "
             "zenoh flags)",
    )
    parser.add_argument(
        "--wire", choices=("per-agent", "per-host"), default="per-agent",
        help="per-agent (default): one sensor and one command message per agent and tick, "
             "on the agent's own keys; per-host: with --agents-per-process N > 1, one message "
             "each way per agent host and tick, holding each of its agents' own readings "
             "(same results, far fewer messages for large swarms)",
    )
    add_viewer_arguments(parser, foxglove=True)
    add_zenoh_arguments(parser)


def default_out(name: str) -> Path:
    """runs/NAME-TIME, with a suffix if two runs start in the same second."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path("runs") / f"{name}-{stamp}"
    k = 1
    while path.exists():
        k += 1
        path = Path("runs") / f"{name}-{stamp}-{k}"
    return path


def _say(console: Console, text: str) -> None:
    for line in text.splitlines():
        # One line per problem, as written: no wrapping at 80 columns, no ":smile:" emoji.
        console.print(line, markup=False, highlight=False, emoji=False, soft_wrap=True)


def main(args: argparse.Namespace) -> int:
    """Exit 0 when every tick ran, 1 if the run failed, 2 on bad input, 130 on Ctrl-C."""
    from tether_agent.registry import load_checked
    from tether_orchestrator.runid import run_id_problem

    err = Console(stderr=True)
    if args.secure:
        problem = _secure_problem(args)
        if problem:
            _say(err, problem)
            return EXIT_BAD_INPUT
    if args.wire == "per-host" and (args.inprocess or args.attach):
        _say(err, "--wire per-host: only for distributed runs that start their own agent "
                  "hosts; drop --inprocess/--attach")
        return EXIT_BAD_INPUT
    if args.run is not None and not args.attach and run_id_problem(args.run):
        # (--attach takes the id the services were started with, as they took it)
        _say(err, f"--run: {run_id_problem(args.run)}")
        return EXIT_BAD_INPUT
    external = _external_ids(args.external)
    if external is None:
        _say(err, "--external: expected agent ids, comma-separated, e.g. --external u0,u3")
        return EXIT_BAD_INPUT
    if not args.secure and not args.inprocess:
        _warn_if_open(args, err)
    if args.attach or args.expect_recorder:
        return _attach_main(args, err)
    problem = _distributed_only_problem(args, external)
    if problem:
        _say(err, problem)
        return EXIT_BAD_INPUT
    if args.agents_per_process < 1:
        _say(err, "--agents-per-process: expected a whole number >= 1, "
                  f"got {args.agents_per_process}")
        return EXIT_BAD_INPUT
    try:
        viewer = None if args.no_recorder else ViewerOptions.from_args(args)
    except ValueError as exc:
        _say(err, str(exc))
        return EXIT_BAD_INPUT
    if args.no_recorder and (args.viewer not in (None, "none") or args.connect_viewer):
        _say(err, "--no-recorder: there is no recording to show in a viewer; drop --viewer")
        return EXIT_BAD_INPUT
    try:
        # controllers and plants too: nothing may start yet
        scenario, _ = load_checked(args.scenario, resources=True)
    except TetherError as exc:
        _say(err, str(exc))
        return EXIT_BAD_INPUT
    if external:
        from tether_orchestrator.runid import outside_problems

        problems = outside_problems(scenario, external)
        if problems:
            _say(err, "\n".join(problems))
            return EXIT_BAD_INPUT
    with ExitStack() as claims:
        try:
            if args.run is not None:  # a chosen id: no other run here may have it meanwhile
                from tether_orchestrator.runid import claim_run_id

                claims.enter_context(claim_run_id(args.run))
            out = args.out or default_out(scenario.name)
            run = RunDirectory.create(out, force=args.force)
        except TetherError as exc:
            _say(err, str(exc))
            return EXIT_BAD_INPUT
        return _run_and_report(args, err, scenario, run, out, viewer, external)


def _run_and_report(args: argparse.Namespace, err: Console, scenario, run: RunDirectory,  # type: ignore[no-untyped-def]
                    out: Path, viewer: ViewerOptions | None, external: list[str]) -> int:
    if viewer is not None and viewer.announce():  # one line, unwrapped: it holds a URL
        err.print(viewer.announce(), markup=False, highlight=False, soft_wrap=True)
    try:
        with progress_bar(scenario.name, enabled=not args.quiet) as progress:
            outcome = _run(args, scenario, run, progress, viewer, lambda text: _say(err, text),
                           external)
    except KeyboardInterrupt:
        _say(err, f"Interrupted; the run directory records how far it got: {out}")
        return EXIT_INTERRUPTED
    except SimulationError as exc:
        _say(err, f"The run failed: {exc}")
        _say(err, f"Run directory: {out}")
        return EXIT_FAILED
    if not args.quiet:
        print_summary(outcome.metrics, out, foxglove=viewer.foxglove_url
                      if viewer is not None and viewer.foxglove else None)
    if outcome.status == "interrupted":
        _say(err, f"Interrupted at tick {outcome.metrics['ticks']}; the run directory holds "
                  f"every tick up to it: {out}")
        return EXIT_INTERRUPTED
    return _exit_code(outcome.status, outcome.metrics, err)


def _exit_code(status: str, metrics: dict[str, Any], err: Console) -> int:
    """0 for a completed run and for one an operator stopped (`tether ctl RUN stop`: what
    was asked for, not a failure); 1 for any other early end."""
    if status == "completed":
        return 0
    reason = metrics.get("stop_reason", "")
    if status == "stopped" and metrics.get("stopped_by") == "operator":
        _say(err, f"The run was stopped by an operator at tick {metrics['ticks']}: {reason}")
        return 0
    _say(err, f"The run {status} at tick {metrics['ticks']}: {reason}")
    return EXIT_FAILED


def _run(args: argparse.Namespace, scenario, run: RunDirectory, progress,  # type: ignore[no-untyped-def]
         viewer: ViewerOptions | None, say, external: list[str]) -> RunOutcome:
    if args.inprocess:
        from tether_orchestrator.inprocess import run_inprocess

        outcome = run_inprocess(scenario, run, progress)[1]
        if viewer is not None:
            _record_inprocess(run, viewer, say)
        return outcome
    from tether_orchestrator.distributed import run_distributed

    return run_distributed(
        scenario, run, ZenohOptions.from_args(args),
        agents_per_process=args.agents_per_process,
        startup_timeout=args.startup_timeout,
        progress=progress,
        recorder=viewer,
        say=say,
        secure=args.secure,
        wire=args.wire,
        run_id=args.run,
        external=external,
        paused=args.paused,
    )


def _external_ids(values: list[str] | None) -> list[str] | None:
    """The ids of ``--external`` (repeatable, comma-separated), without repeats; None if
    the flag was given without an id."""
    if values is None:
        return []
    ids = [a.strip() for v in values for a in v.split(",") if a.strip()]
    return list(dict.fromkeys(ids)) or None


def _distributed_only_problem(args: argparse.Namespace, external: list[str]) -> str:
    """Why --run or --external cannot go with the other flags of a run that starts its own
    services, or ''."""
    if args.inprocess and args.run is not None:
        return "--run: an in-process run has no bus, so no run id; drop --run or --inprocess"
    if args.inprocess and args.viewer == "foxglove":
        return ("--viewer foxglove: an in-process run has nothing to stream while it goes; "
                "run it, then serve it with `tether view DIR --foxglove`")
    if args.paused and (args.inprocess or args.attach):
        return ("--paused: only a run that starts its own world can start paused (an "
                "in-process run has no clock to operate; attached services were started "
                "elsewhere: start their world with `tether world --paused`)")
    if not external:
        return ""
    if args.inprocess:
        return ("--external: an in-process run has no bus for outside agents to join; "
                "drop --inprocess")
    if args.wire == "per-host":
        return ("--external: an outside agent speaks the per-agent wire (its own sensor and "
                "command keys), which the world does not serve with --wire per-host; drop "
                "--wire per-host")
    return ""


def _warn_if_open(args: argparse.Namespace, err: Console) -> None:
    """One line if this run's sessions listen beyond loopback with no access control."""
    from tether_bus.config import access_control_on, listen_endpoints
    from tether_bus.security import unauthenticated_warning

    options = ZenohOptions.from_args(args)
    try:
        endpoints = listen_endpoints(options, args.mode or "peer")
    except Exception:  # a bad config file: opening the session will say why
        return
    if not access_control_on(options):
        warning = unauthenticated_warning(endpoints, "this run")
        if warning:
            _say(err, warning)


def _secure_problem(args: argparse.Namespace) -> str:
    """Why --secure cannot go with the other flags, or ''."""
    if args.inprocess:
        return "--secure: an in-process run has no bus to secure; drop --inprocess"
    if args.attach or args.expect_recorder:
        return ("--secure: attached services were started elsewhere, with their own zenoh "
                "configuration; drop --attach (secure those with `tether router -c` rules)")
    if args.external:
        return ("--secure: outside agents would need credentials made for the run (the router "
                "lets in only the processes it starts); drop --external (docs/agents.md)")
    if args.mode or args.connect or args.listen or args.config:
        return ("--secure: the run starts its own router and makes every session's "
                "configuration; drop -m/-e/-l/-c")
    return ""


def _record_inprocess(run: RunDirectory, viewer: ViewerOptions, say) -> None:  # type: ignore[no-untyped-def]
    """The in-process run's recording, from its run directory: the recorder's own logging
    code and layout, after the run, so that the reference run's timing is untouched."""
    from tether_core.errors import TetherError
    from tether_recorder.offline import record_run_dir

    try:
        record_run_dir(run.path, viewer=viewer, say=say)
    except (TetherError, OSError) as exc:
        say(f"No recording: {exc}")


def _attach_main(args: argparse.Namespace, err: Console) -> int:
    """`tether run --attach --run RUN`: start, follow and report services already running."""
    import json

    from tether_orchestrator.attach import run_attached
    from tether_schemas.loading import load_scenario

    problems = []
    if not args.attach:
        problems.append("--expect-recorder goes with --attach")
    if args.external:
        problems.append("--external: with --attach every service is started elsewhere "
                        "already; drop --external")
    if args.attach and not args.run:
        problems.append("--attach: needs --run RUN, the run id the services were started with")
    if args.inprocess:
        problems.append("--inprocess: cannot attach to services and run in process at once")
    if args.paused:
        problems.append("--paused: attached services were started elsewhere: start their "
                        "world with `tether world --paused`")
    if args.agents_per_process != 1 or args.viewer not in (None, "none") or args.connect_viewer:
        problems.append("--agents-per-process and --viewer are chosen where the services start; "
                        "drop them with --attach")
    if problems:
        for line in problems:
            _say(err, line)
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
    except TetherError as exc:
        _say(err, str(exc))
        return EXIT_BAD_INPUT
    try:
        with progress_bar(scenario.name, enabled=not args.quiet) as progress:
            metrics = run_attached(scenario, args.run, ZenohOptions.from_args(args),
                                   expect_recorder=args.expect_recorder,
                                   startup_timeout=args.startup_timeout, progress=progress,
                                   say=lambda text: _say(err, text))
    except KeyboardInterrupt:
        _say(err, "Interrupted; the world's run directory records how far it got.")
        return EXIT_INTERRUPTED
    except SimulationError as exc:
        _say(err, f"The run failed: {exc}")
        return EXIT_FAILED
    where = args.out or Path("(the world's --out, on the world's host)")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if not args.quiet:
        print_summary(metrics, where)
    if "Ctrl-C" in str(metrics.get("stop_reason", "")):
        return EXIT_INTERRUPTED
    return _exit_code(str(metrics.get("status")), metrics, err)
