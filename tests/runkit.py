"""Running `tether` as a user does, checking that a run was made as it was asked, and
checking a run against the in-process reference."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from scenkit import ROOT
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

__all__ = ["ROOT", "assert_made_as_asked", "assert_same_trajectory", "expected_making",
           "run_document", "tether"]


def tether(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """`python -m tether_cli.main ARGS` from the repository root, output captured."""
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def run_document(doc: dict[str, Any], tmp_path: Path, *flags: str,
                 timeout: float = 300.0, restarts: int = 0) -> Path:
    """Write ``doc`` as a scenario file, `tether run` it quietly with ``flags``, check
    that the run was made as they asked (:func:`assert_made_as_asked`; ``restarts``:
    the process restarts it must at least have made), return its run directory."""
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    result = tether("run", str(path), "--out", str(out), "-q", *flags, timeout=timeout)
    assert result.returncode == 0, result.stderr
    assert_made_as_asked(out, doc, *flags, restarts=restarts)
    return out


def _run_flags() -> argparse.ArgumentParser:
    """The flags of `tether run` that decide how a run is made, parsed here (not with
    the product's parser, so that a flag the product drops is still seen)."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--inprocess", action="store_true")
    parser.add_argument("--agents-per-process", type=int, default=1)
    parser.add_argument("--wire", default="per-agent")
    parser.add_argument("--no-recorder", action="store_true")
    parser.add_argument("--secure", action="store_true")
    return parser


def expected_making(doc: dict[str, Any], *flags: str, restarts: int = 0) -> dict[str, Any]:
    """What metrics.json must say of how a `tether run` of ``doc`` with ``flags`` was
    made: mode, wire and agent_processes exactly, and the least processes_started
    (the world, each agent process or host, the recorder unless --no-recorder, the
    router with --secure, and ``restarts`` restarts)."""
    args, _ = _run_flags().parse_known_args(list(flags))
    if args.inprocess:
        return {"mode": "inprocess", "wire": None, "agent_processes": 0,
                "processes_started": 0}
    agents = math.ceil(len(doc["agents"]) / args.agents_per_process)
    least = 1 + agents + (not args.no_recorder) + args.secure + restarts
    return {"mode": "distributed", "wire": args.wire, "agent_processes": agents,
            "processes_started": least}


def assert_made_as_asked(run_dir: Path, doc: dict[str, Any], *flags: str,
                         restarts: int = 0) -> None:
    """The run directory's metrics.json says the run was made as ``flags`` asked: in
    process only with --inprocess, the wire --wire named (per-agent by default), one
    agent process per ``--agents-per-process N`` agents (1 per agent by default), and
    at least the service processes that takes (:func:`expected_making`)."""
    want = expected_making(doc, *flags, restarts=restarts)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    missing = [k for k in want if k not in metrics]
    assert not missing, f"metrics.json does not say how the run was made: no {missing}"
    got = {k: metrics[k] for k in want}
    exact = ("mode", "wire", "agent_processes")
    assert {k: got[k] for k in exact} == {k: want[k] for k in exact}, \
        f"flags {list(flags)}: the run was made as {got}, asked for {want}"
    started = got["processes_started"]
    assert isinstance(started, int) and not isinstance(started, bool), started
    if want["mode"] == "inprocess":
        assert started == 0, f"an in-process run started {started} processes"
    else:
        assert started >= want["processes_started"], \
            f"flags {list(flags)}: {started} processes started, at least " \
            f"{want['processes_started']} needed"


def assert_same_trajectory(run_dir: Path, doc: dict[str, Any]) -> None:
    """The run's trajectory.npz equals the in-process run of ``doc``, bit for bit (and its
    whole state, for plants with more than x, y, theta). The reference goes unpaced:
    pacing changes when ticks happen, never what they compute."""
    unpaced = {**doc, "time": {**doc["time"], "realtime": 0}} if "time" in doc else doc
    reference = run_inprocess(parse_scenario(unpaced))[0].trajectory()
    got = np.load(run_dir / "trajectory.npz")
    assert ("state" in got.files) == ("state" in reference)
    for key in ("t", "pose", "control", "phi", *(("state",) if "state" in reference else ())):
        assert got[key].dtype == np.float64, key
        assert got[key].shape == reference[key].shape, key
        assert got[key].tobytes() == reference[key].tobytes(), f"{key} differs"
    assert list(got["agent_ids"]) == list(reference["agent_ids"])
