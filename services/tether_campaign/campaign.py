"""The campaign file: a scenario, a mode, placement seeds and a grid of dotted paths.

Validated with pydantic like scenarios; every problem is a ``Problem`` with the
field's path (``grid["task.gain"]: ...``), raised together as ScenarioInvalid.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from tether_core.errors import Problem, ScenarioInvalid
from tether_schemas.loading import parse_yaml

from .grid import parse_path

MAX_FILE_BYTES = 1024 * 1024
MAX_RUNS = 10_000_000


class Seeds(BaseModel):
    """Placement seeds ``first .. first + count - 1`` (as ``tether sweep``)."""

    model_config = ConfigDict(extra="forbid")
    first: int = Field(0, ge=0, description="the first placement seed")
    count: int = Field(ge=1, le=1_000_000, description="how many seeds per cell")

    def values(self) -> range:
        return range(self.first, self.first + self.count)


class Campaign(BaseModel):
    """One campaign file."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$", description="the campaign's name")
    scenario: str = Field(min_length=1, description="scenario file, relative to this file")
    mode: Literal["inprocess", "distributed"] = Field(
        "inprocess", description="inprocess: run_inprocess in a Dask worker; distributed: a "
        "real `tether run` with its processes per run")
    seeds: Seeds
    grid: dict[str, list[Any]] = Field(
        default_factory=dict, description="dotted scenario paths -> values; the cartesian "
        "product of the lists is the campaign's cells")

    @field_validator("grid")
    @classmethod
    def _grid(cls, grid: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for path, values in grid.items():
            parse_path(path)  # ValueError naming what is wrong
            if not values:
                raise ValueError(f"{path}: an empty list of values gives no cell")
            seen = [json.dumps(v, sort_keys=True) for v in values]
            if len(set(seen)) != len(seen):
                raise ValueError(f"{path}: a value is given twice (two equal cells)")
        return grid

    def cell_count(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    def run_count(self) -> int:
        return self.cell_count() * self.seeds.count


def load_campaign(path: str | Path) -> tuple[Campaign, Path]:
    """The campaign file, validated, and its scenario file's path (ScenarioInvalid else)."""
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()[: MAX_FILE_BYTES + 1]
    except OSError as e:
        raise ScenarioInvalid([Problem("", f"cannot read the campaign file: "
                                           f"{e.strerror or e}")], source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioInvalid([Problem("", "larger than 1 MiB; not a campaign file")], source)
    try:
        data = parse_yaml(raw.decode("utf-8-sig"), source)
    except UnicodeDecodeError as e:
        raise ScenarioInvalid([Problem("", f"not YAML: not UTF-8 text ({e.reason})")],
                              source) from None
    campaign = parse_campaign(data, source)
    return campaign, (path.parent / campaign.scenario)


def parse_campaign(data: object, source: str = "") -> Campaign:
    if not isinstance(data, dict):
        raise ScenarioInvalid([Problem("", "expected a mapping with the keys "
                                           + ", ".join(Campaign.model_fields))], source)
    try:
        campaign = Campaign.model_validate(data)
    except ValidationError as e:
        raise ScenarioInvalid([_problem(err) for err in e.errors()], source) from None
    if campaign.run_count() > MAX_RUNS:
        raise ScenarioInvalid([Problem("grid", f"{campaign.run_count()} runs; at most "
                                               f"{MAX_RUNS} in one campaign")], source)
    return campaign


def _problem(err: Any) -> Problem:
    loc = [str(p) if not isinstance(p, int) else p for p in err["loc"]]
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i > 0 and loc[i - 1] == "grid":
            out += f"[{json.dumps(part)}]"
        else:
            out += f".{part}" if out else part
    message = str(err["msg"]).removeprefix("Value error, ")
    return Problem(out, message)


def fingerprint(campaign: Campaign, scenario_doc: dict[str, Any]) -> str:
    """What makes a directory's runs this campaign's: the scenario, the mode, the grid
    (the seeds may grow: a resumed campaign with more seeds runs only the new ones)."""
    blob = json.dumps({"scenario": scenario_doc, "mode": campaign.mode, "grid": campaign.grid},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()
