"""Running `tether` as a user does, and checking a run against the in-process reference."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

ROOT = Path(__file__).resolve().parent.parent


def tether(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """`python -m tether_cli.main ARGS` from the repository root, output captured."""
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def run_document(doc: dict[str, Any], tmp_path: Path, *flags: str,
                 timeout: float = 300.0) -> Path:
    """Write ``doc`` as a scenario file, `tether run` it quietly, return its run directory."""
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    result = tether("run", str(path), "--out", str(out), "-q", *flags, timeout=timeout)
    assert result.returncode == 0, result.stderr
    return out


def assert_same_trajectory(run_dir: Path, doc: dict[str, Any]) -> None:
    """The run's trajectory.npz equals the in-process run of ``doc``, bit for bit."""
    reference = run_inprocess(parse_scenario(doc))[0].trajectory()
    got = np.load(run_dir / "trajectory.npz")
    for key in ("t", "pose", "control", "phi"):
        assert got[key].dtype == np.float64, key
        assert got[key].shape == reference[key].shape, key
        assert got[key].tobytes() == reference[key].tobytes(), f"{key} differs"
    assert list(got["agent_ids"]) == list(reference["agent_ids"])
