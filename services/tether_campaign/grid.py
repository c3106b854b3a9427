"""Dotted paths into a scenario document, the grid's cells, and checking every cell.

A path is keys joined by dots, with list items by index: ``task.gain``,
``faults[0].probability``, ``task.controller.params.gain``. Setting a path creates
missing mappings on the way (the scenario's validation then says what is missing,
e.g. ``task.controller.use``); a list index must exist.
"""

from __future__ import annotations

import copy
import itertools
import json
import re
from dataclasses import dataclass
from typing import Any

from tether_core.errors import Problem, ScenarioError, ScenarioInvalid

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")


def parse_path(path: str) -> list[str | int]:
    """``faults[0].probability`` -> ``['faults', 0, 'probability']`` (ValueError if bad)."""
    out: list[str | int] = []
    for chunk in path.split("."):
        m = _PART.fullmatch(chunk)
        if m is None:
            raise ValueError(f"{path!r} is not a dotted path (e.g. task.gain, "
                             "faults[0].probability)")
        out.append(m.group(1))
        out.extend(int(i) for i in _INDEX.findall(m.group(2)))
    return out


def set_path(doc: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` in ``doc`` in place (ScenarioInvalid naming the path if it cannot be)."""
    parts = parse_path(path)
    node: Any = doc
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = path if last else _prefix(parts[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                size = len(node) if isinstance(node, list) else "no"
                raise ScenarioInvalid([Problem(where, f"no item {part} here ({size} items)")])
            if last:
                node[part] = copy.deepcopy(value)
            else:
                node = node[part]
            continue
        if not isinstance(node, dict):
            raise ScenarioInvalid([Problem(where, f"{_prefix(parts[:i]) or 'the document'} "
                                                  "is not a mapping")])
        if last:
            node[part] = copy.deepcopy(value)
        else:
            if node.get(part) is None:
                node[part] = {} if isinstance(parts[i + 1], str) else []
            node = node[part]


def _prefix(parts: list[str | int]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


@dataclass(frozen=True)
class Cell:
    """One point of the grid: its index in the product (the last path varies fastest)
    and its value per path, in the file's order."""

    index: int
    values: dict[str, Any]

    def label(self) -> str:
        if not self.values:
            return "the scenario as it is"
        return ", ".join(f"{k}: {json.dumps(v)}" for k, v in self.values.items())


def cells(grid: dict[str, list[Any]]) -> list[Cell]:
    """The cartesian product of a campaign's grid, in the file's order."""
    paths = list(grid)
    product = itertools.product(*(grid[p] for p in paths))
    return [Cell(i, dict(zip(paths, combo, strict=True))) for i, combo in enumerate(product)]


def cell_document(base: dict[str, Any], cell: Cell) -> dict[str, Any]:
    doc = copy.deepcopy(base)
    for path, value in cell.values.items():
        set_path(doc, path, value)
    return doc


def check_cells(base: dict[str, Any], all_cells: list[Cell], seed: int,
                source: str) -> tuple[list[dict[str, Any]], list[str]]:
    """Every cell's document, and every problem of every cell (one line each: the
    source, the cell's values, the path, the message). A cell is checked as its first
    run will be: with ``seed`` placed, validated, resolved, every controller found."""
    from tether_agent.registry import choices
    from tether_orchestrator.sweep import seeded_variant
    from tether_schemas.checks import check_plant_resources
    from tether_schemas.loading import parse_scenario

    docs: list[dict[str, Any]] = []
    lines: list[str] = []
    for cell in all_cells:
        # an empty grid (one cell, tether sweep's case) is the scenario file itself
        where = f"{source}: cell {cell.index} ({cell.label()})" if cell.values else source
        try:
            doc = cell_document(base, cell)
            docs.append(doc)
            scenario = parse_scenario(seeded_variant(doc, seed), where)
            choices(scenario, where)
            problems = check_plant_resources(scenario)
            if problems:
                raise ScenarioInvalid(problems, where)
        except ScenarioError as e:
            e.source = e.source or where
            lines.extend(e.lines())
    return docs, lines
