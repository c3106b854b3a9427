"""The paper's scenarios (scenarios/*.yaml) as documents for tests, shortened if asked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
PAPER_NAMES = ("uf_formation", "unicycle_rendezvous")


def paper(name: str, duration: float | None = None, *, realtime: float | None = None,
          agents: int | None = None) -> dict[str, Any]:
    """scenarios/NAME.yaml as a fresh dict: ``duration`` seconds of simulated time
    (time.duration), ``realtime`` pacing (time.realtime), only the first ``agents``
    agents; what is not given stays as in the file."""
    if name not in PAPER_NAMES:
        raise ValueError(f"not a paper scenario: {name!r} (one of {', '.join(PAPER_NAMES)})")
    doc: dict[str, Any] = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    if duration is not None:
        doc["time"]["duration"] = duration
    if realtime is not None:
        doc["time"]["realtime"] = realtime
    if agents is not None:
        if not 0 < agents <= len(doc["agents"]):
            raise ValueError(f"{name} has {len(doc['agents'])} agents, asked for {agents}")
        doc["agents"] = doc["agents"][:agents]
    return doc
