"""Distributed equals in-process, bit for bit: both paper scenarios, five random seeds each,
one agent per process and agent hosts. Each distributed run is a real `tether run`."""

from __future__ import annotations

from pathlib import Path

import pytest

from runkit import assert_same_trajectory, run_document
from scenkit import PAPER_NAMES, paper
from tether_orchestrator.sweep import seeded_variant

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
CASES = [(name, seed) for name in PAPER_NAMES for seed in (None, 0, 1, 2, 3, 4)]


@pytest.mark.parametrize("per_process", [1, 4], ids=["process-per-agent", "hosts-of-4"])
@pytest.mark.parametrize(("name", "seed"), CASES,
                         ids=[f"{n}-{'file' if s is None else f'seed{s}'}" for n, s in CASES])
def test_distributed_equals_inprocess(tmp_path: Path, name: str, seed: int | None,
                                      per_process: int) -> None:
    doc = paper(name)
    if seed is not None:
        doc = seeded_variant(doc, seed)
    out = run_document(doc, tmp_path, "--agents-per-process", str(per_process))
    assert_same_trajectory(out, doc)
