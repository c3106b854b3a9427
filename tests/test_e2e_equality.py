"""Distributed equals in-process, bit for bit: both paper scenarios, five random seeds each,
one agent per process and agent hosts. Each distributed run is a real `tether run`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tether_orchestrator.inprocess import run_inprocess
from tether_orchestrator.sweep import seeded_variant
from tether_schemas.loading import parse_scenario

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
ROOT = Path(__file__).resolve().parent.parent
CASES = [(name, seed) for name in ("uf_formation", "unicycle_rendezvous")
         for seed in (None, 0, 1, 2, 3, 4)]


@pytest.mark.parametrize("per_process", [1, 4], ids=["process-per-agent", "hosts-of-4"])
@pytest.mark.parametrize(("name", "seed"), CASES,
                         ids=[f"{n}-{'file' if s is None else f'seed{s}'}" for n, s in CASES])
def test_distributed_equals_inprocess(tmp_path: Path, name: str, seed: int | None,
                                      per_process: int) -> None:
    doc = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    if seed is not None:
        doc = seeded_variant(doc, seed)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "tether_cli.main", "run", str(path), "--out", str(out), "-q",
         "--agents-per-process", str(per_process)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    reference = run_inprocess(parse_scenario(doc))[0].trajectory()
    got = np.load(out / "trajectory.npz")
    for key in ("t", "pose", "control", "phi"):
        assert got[key].dtype == np.float64
        assert got[key].tobytes() == reference[key].tobytes(), f"{key} differs"
