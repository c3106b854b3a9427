"""Distributed and in-process runs give the paper's metrics bit for bit (README, Results):
metrics.npz array for array, and every task quantity of metrics.json, from `tether run`
of the same shortened paper scenario in both modes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from runkit import run_document
from scenkit import paper

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]

# How a run was made and how fast it went: the only keys of metrics.json that may differ.
HOW = {"mode", "wire", "agent_processes", "processes_started", "wall_time_s", "ticks_per_s"}
# Keys only a distributed run has (it has a bus, a run id and a start-up).
BUS_ONLY = {"run_id", "startup_s", "commands_dropped"}


def task_quantities(metrics: dict[str, Any]) -> dict[str, str]:
    """Every key but HOW and BUS_ONLY, each value as its exact JSON text (floats by repr,
    so equal texts are equal bits; NaN and None compare too)."""
    return {k: json.dumps(v, sort_keys=True) for k, v in metrics.items()
            if k not in HOW | BUS_ONLY}


def assert_same_metrics(distributed: Path, inprocess: Path) -> None:
    """metrics.npz equal bit for bit; metrics.json equal but for HOW (and BUS_ONLY)."""
    got, want = np.load(distributed / "metrics.npz"), np.load(inprocess / "metrics.npz")
    assert sorted(got.files) == sorted(want.files)
    for key in want.files:
        assert got[key].dtype == want[key].dtype, key
        assert got[key].shape == want[key].shape, key
        assert got[key].tobytes() == want[key].tobytes(), f"metrics.npz {key} differs"
    d = json.loads((distributed / "metrics.json").read_text())
    i = json.loads((inprocess / "metrics.json").read_text())
    assert set(d) - set(i) <= BUS_ONLY, set(d) - set(i)
    assert set(i) <= set(d), set(i) - set(d)
    a, b = task_quantities(d), task_quantities(i)
    assert a == b, {k: (a.get(k), b.get(k)) for k in a.keys() | b.keys() if a.get(k) != b.get(k)}


@pytest.mark.parametrize(("name", "duration", "flags"), [
    ("uf_formation", 30.0, ()),  # converges at 25.3 s: convergence_time is compared too
    ("unicycle_rendezvous", 20.0, ("--agents-per-process", "3", "--wire", "per-host")),
], ids=["uf-per-agent", "rendezvous-hosts-per-host-wire"])
def test_distributed_and_inprocess_metrics_are_the_same(tmp_path: Path, name: str,
                                                        duration: float,
                                                        flags: tuple[str, ...]) -> None:
    doc = paper(name, duration)
    (tmp_path / "d").mkdir()
    (tmp_path / "i").mkdir()
    distributed = run_document(doc, tmp_path / "d", *flags)
    inprocess = run_document(doc, tmp_path / "i", "--inprocess")
    metrics = json.loads((distributed / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["commands_dropped"] == 0
    assert_same_metrics(distributed, inprocess)
    if name == "uf_formation":
        assert metrics["converged"] and metrics["convergence_time"] is not None
