"""Tether's scenario file: pydantic models, cross-field checks, random placement, loading."""

from .checks import check_scenario, format_path
from .loading import load_scenario, parse_scenario, read_document, validate_file
from .placement import resolve_starts
from .scenario import (
    MAX_AGENTS,
    MAX_OBSTACLES,
    MAX_TICK_AGENTS,
    MAX_TICKS,
    SCHEMA_VERSION,
    AgentSpec,
    FormationTask,
    LockstepConfig,
    Placement,
    RandomPlacement,
    RendezvousTask,
    Scenario,
    Task,
    TimeConfig,
    WorldConfig,
    scenario_json_schema,
)

__all__ = [
    "MAX_AGENTS",
    "MAX_OBSTACLES",
    "MAX_TICKS",
    "MAX_TICK_AGENTS",
    "SCHEMA_VERSION",
    "AgentSpec",
    "FormationTask",
    "LockstepConfig",
    "Placement",
    "RandomPlacement",
    "RendezvousTask",
    "Scenario",
    "Task",
    "TimeConfig",
    "WorldConfig",
    "check_scenario",
    "format_path",
    "load_scenario",
    "parse_scenario",
    "read_document",
    "resolve_starts",
    "scenario_json_schema",
    "validate_file",
]
