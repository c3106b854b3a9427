"""`tether-deploy`: run a scenario on several machines from one hosts file.

    tether-deploy up HOSTS.yaml SCENARIO [--out DIR] [--run RUN]   start, run, report
    tether-deploy up HOSTS.yaml SCENARIO --print                   only print the commands
    tether-deploy status HOSTS.yaml                                what runs where
    tether-deploy down HOSTS.yaml                                  stop everything

Exit codes: 0 the run completed (or the command succeeded), 1 a host failed or
the run did not complete (the host is named), 2 bad input (the field is
named), 130 Ctrl-C. docs/deploy.md explains the hosts file.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from tether_core.errors import DeployError, InputError, SimulationError, TetherError, UsageError
from tether_deploy.hosts import HostsFile, check_against, load_hosts, open_listeners
from tether_deploy.plan import Plan, make_plan, recorder_dir, targets_of
from tether_deploy.transport import Target, default_python

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def say(text: str) -> None:
    print(text, flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tether-deploy", description="Run a Tether scenario across machines.",
        epilog="exit codes: 0 success, 1 a host or the run failed, 2 bad input, "
               "130 interrupted; see docs/deploy.md")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    up = sub.add_parser("up", help="start every service, run the scenario, report")
    up.add_argument("hosts", type=Path, help="hosts file (YAML)")
    up.add_argument("scenario", type=Path, help="scenario file (YAML or JSON)")
    up.add_argument("--out", default=None, metavar="DIR",
                    help="the run directory, on the world's host (default: "
                         "WORLD_HOST_DIR/runs/RUN)")
    up.add_argument("--run", default=None, metavar="RUN",
                    help="run id (default: the scenario's name and 8 random hex digits)")
    up.add_argument("--print", action="store_true", dest="print_only",
                    help="print the command each host must run, in order; start nothing")
    up.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    for name, text in (("status", "show which services run on each host"),
                       ("down", "stop every service of the hosts file, the router last")):
        p = sub.add_parser(name, help=text)
        p.add_argument("hosts", type=Path, help="hosts file (YAML)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "up":
            hosts, scenario = _inputs(args)
            plan = _plan(args, hosts, scenario)
            for warning in open_listeners(hosts):
                print(f"tether-deploy: {warning}", file=sys.stderr)
            if args.print_only:
                print_commands(plan, scenario)
                return EXIT_OK
            return _up(plan, scenario, args.quiet, args.hosts)
        hosts = load_hosts(args.hosts)
    except InputError as exc:
        for line in exc.lines():
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("tether-deploy: interrupted; every service this run started was stopped",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except TetherError as exc:
        print(f"tether-deploy: {exc}", file=sys.stderr)
        return EXIT_FAILED
    targets = list(targets_of(hosts).values())
    if args.command == "status":
        return _status(targets)
    say(f"stopping deployment {hosts.name} on {len(targets)} host(s):")
    from tether_deploy.lifecycle import down

    failed = down(targets, say)
    if failed:
        print(f"tether-deploy: could not stop services on host(s) {', '.join(failed)}",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _inputs(args: argparse.Namespace) -> tuple[HostsFile, Scenario]:
    """The hosts file and the scenario, checked against each other: every problem of both
    files at once (InputError), not only the first file's."""
    from tether_schemas.loading import load_scenario

    problems: list[str] = []
    hosts: HostsFile | None = None
    scenario: Scenario | None = None
    try:
        hosts = load_hosts(args.hosts)
    except InputError as exc:
        problems += exc.lines()
    try:
        scenario = load_scenario(args.scenario)
    except InputError as exc:
        problems += exc.lines()
    if problems or hosts is None or scenario is None:
        raise InputError(problems)
    return hosts, scenario


def _plan(args: argparse.Namespace, hosts: HostsFile, scenario: Scenario) -> Plan:
    from tether_orchestrator.runid import new_run_id

    groups = check_against(hosts, scenario.agent_ids, str(args.hosts))
    run_id = args.run or new_run_id(scenario.name)
    if not all(c.isalnum() or c in "_-" for c in run_id):
        raise UsageError(f"--run: {run_id!r} is not a run id (letters, digits, '_', '-')")
    out = args.out
    if out is not None and not out.startswith("/"):
        if hosts.hosts[hosts.world.host].transport == "ssh":
            raise UsageError(f"--out: {out!r} must be an absolute path on the world's host")
        out = str(Path(out).resolve())  # the world's host shares this file system
    # Started by `up`, the world hears the start within two stages' time-outs.
    start_timeout = None if args.print_only else 2 * hosts.startup_timeout + 30
    return make_plan(hosts, groups, run_id, out, start_timeout)


def _up(plan: Plan, scenario: Scenario, quiet: bool, hosts_file: Path) -> int:
    from tether_deploy.lifecycle import up
    from tether_orchestrator.summary import print_summary, progress_bar

    name = scenario.name
    say(f"deployment {plan.hosts.name}: run {plan.run_id} of {name}")
    for target in sorted({s.target for s in plan.services}, key=lambda t: t.name):
        names = ", ".join(s.name for s in plan.services if s.target == target)
        say(f"  {target.name} ({target.describe()}): {names}; logs in {target.directory}")
    try:
        with progress_bar(name, enabled=not quiet) as progress:
            metrics = up(plan, scenario, say, progress)
    except DeployError:  # a host's failure: "tether-deploy: host H: ...", from main
        raise
    except SimulationError as exc:
        print(f"tether-deploy: the run failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    where = f"{plan.world_host.name}:{plan.run_dir}"
    if quiet:
        say(f"run directory: {where}")
    else:  # the summary ends with the run directory
        print_summary(metrics, Path(where))
    recording = recorder_dir(plan)
    if recording is not None and plan.hosts.recorder is not None:
        say(f"recording: {plan.hosts.recorder.host}:{recording}/recording.rrd")
    if plan.stage(0):
        say(f"the router keeps running; stop it with: {_myself()} down {hosts_file}")
    status = metrics.get("status")
    if status != "completed":
        print(f"tether-deploy: the run {status} at tick {metrics.get('ticks')}: "
              f"{metrics.get('stop_reason', '')}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _status(targets: list[Target]) -> int:
    failed = []
    for target in targets:
        try:
            state = target.status()
        except DeployError as exc:
            say(f"{target.name}: {exc}")
            failed.append(target.name)
            continue
        running = [f"{n} (pid {s['pid']})" for n, s in sorted(state.items()) if s["alive"]]
        say(f"{target.name} ({target.describe()}): "
            f"{', '.join(running) or 'nothing running'}; logs in {target.directory}")
    return EXIT_FAILED if failed else EXIT_OK


def _myself() -> str:
    """How this command was called (deploy/tether-deploy, or python -m tether_deploy), so
    that a printed command works when pasted: tether-deploy is not on PATH."""
    argv0 = sys.argv[0]
    if argv0.endswith("tether-deploy"):
        return shlex.quote(os.path.relpath(argv0) if os.path.isabs(argv0) else argv0)
    return f"{shlex.quote(sys.executable)} -m tether_deploy"


def print_commands(plan: Plan, scenario: Scenario) -> None:
    """What to type on each host, in order, to do what `up` would do."""

    local = Path(f"{plan.run_id}.scenario.json")
    local.write_text(scenario.to_json(), encoding="utf-8")
    print(f"# Run {plan.run_id}. The resolved scenario is in ./{local}; copy it to each host:")
    for host in sorted({s.target.name for s in plan.services if s.stage > 0}):
        print(f"#   {host}: {plan.scenario_files[host]}")
    print(f"# The world's run directory must exist: mkdir -p {shlex.quote(plan.run_dir)}")
    print("# Then start each service in its own terminal (or with nohup), in this order,")
    print("# waiting for each stage to be up before the next:")
    titles = {0: "the router", 1: "the world and the recorder", 2: "the agents"}
    for stage in (0, 1, 2):
        services = plan.stage(stage)
        if services:
            print(f"\n# {stage + 1}. {titles[stage]}")
        current = None
        for s in services:
            if s.target.name != current:
                current = s.target.name
                print(f"# on {current} ({s.target.describe()}):")
            print(shlex.join(s.argv))
    expect = " --expect-recorder" if plan.hosts.recorder else ""
    print(f"\n# 4. from any machine that reaches the router at {plan.connect}:")
    print(f"{shlex.quote(plan.hosts.python or default_python())} -m tether_cli.main run "
          f"./{local} --attach --run {plan.run_id}{expect} -m client -e {plan.connect}")
