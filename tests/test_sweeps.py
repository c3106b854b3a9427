"""Random starts: success rates of both tasks over many seeds (floors measured, docs/results.md)."""

from __future__ import annotations

import pytest

from scenkit import paper
from tether_campaign.sweep import seeded_variant, sweep
from tether_schemas.loading import parse_scenario


def rows(name: str, seeds: int, **task: object) -> list[dict]:  # type: ignore[type-arg]
    doc = paper(name)
    doc["task"].update(task)
    return list(sweep(doc, range(seeds)))


def test_seeded_variant_is_reproducible_and_differs_across_seeds() -> None:
    doc = paper("unicycle_rendezvous")
    a = parse_scenario(seeded_variant(doc, 3)).starts_array()
    b = parse_scenario(seeded_variant(doc, 3)).starts_array()
    c = parse_scenario(seeded_variant(doc, 4)).starts_array()
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()


@pytest.mark.slow
def test_formation_from_20_random_starts() -> None:
    result = rows("uf_formation", 20)
    assert all(r["connected_throughout"] for r in result)
    assert sum(r["success"] for r in result) >= 19


@pytest.mark.slow
def test_rendezvous_from_20_random_starts() -> None:
    result = rows("unicycle_rendezvous", 20)
    assert all(r["connected_throughout"] for r in result)
    assert sum(r["success"] for r in result) >= 19


@pytest.mark.slow
def test_reverse_mode_heading_from_20_random_starts() -> None:
    result = rows("unicycle_rendezvous", 20, heading_mode="reverse")
    assert sum(r["success"] for r in result) >= 19
    assert sum(r["final_heading_error"] < 0.05 for r in result) >= 18
