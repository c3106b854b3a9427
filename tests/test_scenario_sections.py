"""Every section of the scenario answers an unknown key alike: the path, "did you mean",
and the keys it takes (the sections are read off the models, so none is left out)."""

from __future__ import annotations

from typing import Any

import pytest

from test_scenario_schema import formation_doc, problems_of
from tether_schemas.scenario import Scenario
from tether_schemas.sections import sections


def _section_of(doc: dict[str, Any], path: tuple[str | int, ...]) -> dict[str, Any]:
    node: Any = doc
    for part in path:
        node = node[part]
    assert isinstance(node, dict)
    return node


@pytest.mark.parametrize(("path", "key", "typo"), [
    (("metrics",), "fiedler_every", "fiedler_evry"),
    (("time",), "duration", "durration"),
    (("world",), "sensing_radius", "sensing_radios"),
    (("task",), "edges", "egdes"),
    (("agents", 0), "dynamics", "dynamic"),
    (("lockstep",), "on_miss", "on_mis"),
    (("noise",), "range_std", "range_sdt"),
    (("placement",), "radius", "radus"),
])
def test_a_typo_is_answered_with_the_key_meant_and_the_keys_taken(
        path: tuple[str | int, ...], key: str, typo: str) -> None:
    doc = formation_doc()
    doc.setdefault("metrics", {})
    doc.setdefault("lockstep", {})
    doc.setdefault("noise", {})
    _section_of(doc, path)[typo] = 1
    where = ".".join(str(p) for p in path).replace(".0", "[0]")
    by_path = {p.path: p.message for p in problems_of(doc)}
    message = by_path[f"{where}.{typo}"]
    assert f"did you mean {key!r}?" in message
    assert "expected one of: " in message and key in message.split("expected one of: ")[1]


def test_every_section_of_the_model_is_known() -> None:
    top = {loc[0] for loc in sections(Scenario) if loc}
    nested = {name for name, info in Scenario.model_fields.items()
              if "tether_schemas" in repr(info.annotation)}
    assert nested == top
    assert ("metrics",) in sections(Scenario)
