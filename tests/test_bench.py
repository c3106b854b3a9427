"""The benchmark suite's parts work (a smoke test; the figures come from bench/suite.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from report import markdown, plot  # noqa: E402
from suite import machine, measure, plan  # noqa: E402


@pytest.mark.e2e
def test_measurements_and_report(tmp_path: Path) -> None:
    grid = {"task": "formation", "n": 12, "duration": 1.0, "per_process": 4}
    rows = []
    for group, spec in [
        ("scale", {"kind": "bare", **grid, "wire": "per-host", "recorder": True}),
        ("scale", {"kind": "run", "mode": "distributed", **grid, "wire": "per-host",
                   "recorder": True}),
        ("scale", {"kind": "run", "mode": "inprocess", **grid}),
        ("sensing", {"kind": "sensing", **grid, "repeat": 1}),
    ]:
        row = measure(spec) | {"group": group}
        assert "error" not in row, row
        rows.append(row)
    bare, run, inproc, sensing = rows
    assert bare["rate"] > 0 and run["rate"] > 0 and inproc["rate"] > 0
    assert run["ticks"] == 10 and run["connected"] is True
    assert {"world", "recorder", "host-a0-a3"} <= set(run["peak_mb"])
    assert sensing["tree_ms"] > 0 and sensing["all_pairs_ms"] > 0 and sensing["lists_ms"] > 0
    results = {"machine": machine(), "hosts": 3, "quick": True, "command": "test",
               "when": "now", "rows": rows}
    table = markdown(results)
    assert "| 12 |" in table and "Machine:" in table and "**Targets**" in table
    plot(results, tmp_path / "rate.png")
    assert (tmp_path / "rate.png").stat().st_size > 1000


def test_the_plan_covers_every_figure() -> None:
    steps = plan([20, 1000], 4, [10000], quick=False)
    groups = {g for g, _ in steps}
    assert groups == {"uf", "scale", "big", "sensing", "memory", "messages", "learn"}
    # issue 23: the environment over uf_formation and 1000 agents, random and MLP actions
    env = [s for g, s in steps if g == "learn"]
    assert {s.get("n") for s in env} == {None, 1000} and any(s.get("policy") for s in env)
    # issue 21: uf_formation and the largest per-host run again, with messages
    talk = [s for g, s in steps if g == "messages"]
    assert [s.get("n") for s in talk] == [None, 1000] and all(s["messages"] == 64 for s in talk)
    per_host = [s for g, s in steps if s.get("wire") == "per-host" and s.get("n") == 1000]
    assert all(s["per_process"] == 250 for s in per_host)
    # lambda_2's share of the rendezvous gap: the same run with it every 10th tick
    assert any(s.get("task") == "rendezvous" and s.get("fiedler_every") == 10 for s in per_host)
