"""Read a scenario file into a checked, resolved Scenario, or raise a ScenarioError.

Every way a file can be wrong ends as Problems with field paths: nothing from
pydantic, PyYAML, json or the OS escapes. YAML is parsed in two steps
(compose, then construct) so that the node graph can be inspected first:
aliases may make a small file expand into an enormous document ("billion
laughs"), which pydantic would then walk node by node.
"""

from __future__ import annotations

import difflib
import json
import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from tether_core.errors import PlacementError, Problem, ScenarioError, ScenarioInvalid
from tether_plants.registry import resolve_paths

from .checks import check_scenario, format_path
from .faults import FAULT_KINDS

try:  # libyaml: ~10x faster, and it refuses nesting deeper than 1000 levels by itself
    from yaml import CSafeLoader as _YamlLoader
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    from yaml import SafeLoader as _YamlLoader  # type: ignore[assignment]
from .placement import resolve_starts
from .scenario import Scenario
from .sections import sections, tags

MAX_FILE_BYTES = 5 * 1024 * 1024
# Nodes after alias expansion. 10**5 would be too few: 10 000 agents (MAX_AGENTS) with
# [x, y, theta] starts are ~10 nodes each, plus their shape entries and edges.
MAX_NODES = 1_000_000
MAX_DEPTH = 64  # a scenario nests 5 levels deep; anything far deeper is not a scenario

_SECTIONS = sections(Scenario)
# Where pydantic puts a discriminated union's tag into the loc (dropped from paths).
_TAGGED = tags(Scenario)
_TOP_KEYS = ", ".join(Scenario.model_fields)


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate, check and resolve a scenario file (.json is JSON, anything else YAML)."""
    return parse_scenario(read_document(path), str(path))


def read_document(path: str | Path) -> dict[str, Any]:
    """The file's top-level mapping, unvalidated (for tools that edit it, e.g. sweeps), with
    the plants' file paths (an FMU's) made absolute against the file's folder."""
    source = str(path)
    doc = _as_mapping(_read(Path(path), source), source)
    return resolve_plant_paths(doc, str(Path(path).resolve().parent))


def resolve_plant_paths(doc: dict[str, Any], folder: str) -> dict[str, Any]:
    """``doc`` with every plant spec's file paths absolute against ``folder``
    (Dynamics.resolve_paths), a copy where anything changes; what is not a spec is left
    to validation."""

    def resolved(spec: object) -> object:
        if (isinstance(spec, dict) and isinstance(spec.get("use"), str)
                and isinstance(spec.get("params"), dict)):
            params = resolve_paths(spec["use"], spec["params"], folder)
            if params != spec["params"]:
                return {**spec, "params": params}
        return spec

    out = doc
    agents, plants = doc.get("agents"), doc.get("plants")
    if isinstance(agents, list):
        new = list(agents)
        for k, a in enumerate(agents):  # a name (most agents) has no params to resolve
            if isinstance(a, dict) and isinstance(a.get("dynamics"), dict):
                spec = resolved(a["dynamics"])
                if spec is not a["dynamics"]:
                    new[k] = {**a, "dynamics": spec}
        if any(x is not y for x, y in zip(new, agents, strict=True)):
            out = {**out, "agents": new}
    if isinstance(plants, dict):
        fixed = {name: resolved(spec) for name, spec in plants.items()}
        if any(fixed[name] is not plants[name] for name in plants):
            out = {**out, "plants": fixed}
    return out


def validate_file(path: str | Path) -> list[Problem]:
    """Every problem of a scenario file, including placement; [] when it can run."""
    try:
        load_scenario(path)
    except ScenarioError as e:
        return e.problems
    return []


def parse_scenario(data: object, source: str = "") -> Scenario:
    """Validate, check and resolve already-parsed data (a mapping); a plant's relative file
    path is taken relative to the working directory (a file's, by :func:`load_scenario`,
    relative to its folder)."""
    data = resolve_plant_paths(_as_mapping(data, source), os.getcwd())
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as e:
        errors = _one_branch(e.errors())
        problems = list(dict.fromkeys(_problem(err) for err in errors))  # dedupe
        raise ScenarioInvalid(problems, source) from None
    problems = check_scenario(scenario)
    if problems:
        raise ScenarioInvalid(problems, source)
    try:
        resolved = resolve_starts(scenario)
    except PlacementError as e:
        raise PlacementError(e.problems, source) from None
    # Placement's rules are stricter than the checks, so this only fails on a placement bug.
    problems = check_scenario(resolved)
    if problems:
        raise PlacementError(problems, source)
    return resolved


# -- reading ---------------------------------------------------------------------------


def _as_mapping(data: object, source: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        got = "empty" if data is None else f"a {_kind(data)}"
        raise ScenarioInvalid([Problem("", f"the document is {got}; expected a mapping with "
                                           f"the keys {_TOP_KEYS}")], source)
    return data


def _fail(message: str, source: str) -> ScenarioInvalid:
    return ScenarioInvalid([Problem("", message)], source)


def _read(path: Path, source: str) -> object:
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)  # never read all of a huge (or endless) file
    except FileNotFoundError:
        raise _fail("file not found", source) from None
    except IsADirectoryError:
        raise _fail("is a directory; expected a scenario file (.yaml or .json)", source) from None
    except OSError as e:
        raise _fail(f"cannot read the file: {e.strerror or e}", source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise _fail(f"file is larger than {MAX_FILE_BYTES // 2**20} MiB, the limit for a "
                    "scenario file", source)
    if b"\x00" in raw:
        raise _fail("binary file (contains NUL bytes); expected YAML or JSON text", source)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise _fail(f"not UTF-8 text: byte 0x{raw[e.start]:02x} at line {line} "
                    "cannot be decoded", source) from None
    if path.suffix.lower() == ".json":
        return _parse_json(text, source)
    return _parse_yaml(text, source)


def _parse_json(text: str, source: str) -> object:
    def no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise _fail(f"JSON syntax error: duplicate key {key!r} in an object", source)
            out[key] = value
        return out

    try:
        return json.loads(text, object_pairs_hook=no_duplicates)
    except json.JSONDecodeError as e:
        raise _fail(f"JSON syntax error at line {e.lineno}, column {e.colno}: {e.msg}",
                    source) from None
    except RecursionError:
        raise _fail("JSON nested too deeply to be a scenario", source) from None
    except ValueError as e:  # e.g. an integer literal with more than 4300 digits
        raise _fail(f"JSON value error: {e}", source) from None


def parse_yaml(text: str, source: str = "") -> object:
    """YAML text as Python objects, safely; ScenarioInvalid with the line and column of a
    syntax error (also for other YAML files of Tether's: hosts files, campaigns)."""
    return _parse_yaml(text, source)


def _parse_yaml(text: str, source: str) -> object:
    loader = None
    try:
        loader = _YamlLoader(text)  # the pure-Python reader checks the characters here
        node = loader.get_single_node()
        if node is None:
            return None
        _inspect(node, source)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as e:
        raise _fail(_yaml_message(e), source) from None
    except yaml.reader.ReaderError as e:  # a control character; its str() takes two lines
        line = text.count("\n", 0, e.position) + 1
        column = e.position - (text.rfind("\n", 0, e.position) + 1) + 1
        raise _fail(f"YAML syntax error at line {line}, column {column}: character "
                    f"#x{e.character:04x}: {e.reason}", source) from None
    except yaml.YAMLError as e:
        raise _fail("YAML error: " + " ".join(str(e).split()), source) from None
    except RecursionError:
        raise _fail("YAML nested too deeply to be a scenario", source) from None
    except ValueError as e:  # e.g. an integer literal with more than 4300 digits
        raise _fail(f"YAML value error: {e}", source) from None
    finally:
        if loader is not None:
            loader.dispose()


def _yaml_message(e: yaml.MarkedYAMLError) -> str:
    def at(mark: yaml.Mark | None) -> str:
        return f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""

    kind = "YAML error" if isinstance(e, yaml.constructor.ConstructorError) else "YAML syntax error"
    text = f"{kind}{at(e.problem_mark or e.context_mark)}: "
    if e.context and e.problem and e.problem.startswith("but "):  # "expected X, but found Y"
        return text + f"{e.context}, {e.problem}"
    text += e.problem or e.context or "cannot be parsed"
    if e.context and e.problem:  # e.g. "while parsing a flow sequence" that never closed
        text += f" ({e.context}{at(e.context_mark)})"
    return text


def _inspect(root: yaml.Node, source: str) -> None:
    """Refuse alias bombs, recursive aliases, absurd nesting and duplicate keys."""
    sizes: dict[int, int] = {}  # id(node) -> nodes in its expansion (aliases share nodes)
    open_nodes: set[int] = set()

    def size(node: yaml.Node, loc: tuple[str | int, ...]) -> int:
        if id(node) in sizes:
            return sizes[id(node)]
        if id(node) in open_nodes:
            where = format_path(loc)
            raise ScenarioInvalid([Problem(where, f"{'' if where else 'the document '}refers "
                                                  "to itself through a YAML alias (anchored at "
                                                  f"line {node.start_mark.line + 1}); a scenario "
                                                  "cannot be recursive")], source)
        if len(loc) > MAX_DEPTH:
            raise _fail(f"YAML nested more than {MAX_DEPTH} levels deep", source)
        open_nodes.add(id(node))
        total = 1
        if isinstance(node, yaml.SequenceNode):
            for k, child in enumerate(node.value):
                total += size(child, (*loc, k))
        elif isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else "?"
                if name in seen and name != "<<":
                    raise ScenarioInvalid([Problem(format_path((*loc, name)),
                                                   f"duplicate key {name!r} at line "
                                                   f"{key.start_mark.line + 1} (first at line "
                                                   f"{seen[name]})")], source)
                seen[name] = key.start_mark.line + 1
                total += size(key, (*loc, name)) + size(value, (*loc, name))
        open_nodes.discard(id(node))
        if total > MAX_NODES:
            raise _fail(f"the document expands to more than {MAX_NODES} YAML nodes (through "
                        "aliases?); that is not a scenario", source)
        sizes[id(node)] = total
        return total

    size(root, ())


# -- pydantic errors -------------------------------------------------------------------


def _kind(value: object) -> str:
    return {dict: "mapping", list: "list", str: "string", bool: "boolean", int: "integer",
            float: "number", type(None): "null"}.get(type(value), type(value).__name__)


def _got(value: object) -> str:
    text = repr(value)
    if isinstance(value, dict | list):
        return f"a {_kind(value)}" + (f" {text}" if len(text) <= 40 else "")
    return text if len(text) <= 60 else text[:57] + "..."


def _section(loc: tuple[str | int, ...]) -> type[BaseModel] | None:
    key = tuple(int if isinstance(part, int) else part for part in loc)
    found = _SECTIONS.get(key)
    for k, part in enumerate(key):  # a mapping's key (plants.NAME): str in the pattern
        if found is None and isinstance(part, str) and k:
            found = _SECTIONS.get((*key[:k], str, *key[k + 1:]))
    return found


# The branches of a plant's union (a name, or {use, params, integrator}) in pydantic's loc.
_NAME_BRANCH, _SPEC_BRANCH = "constrained-str", "DynamicsSpec"


def _one_branch(errors: list[ErrorDetails]) -> list[ErrorDetails]:
    """A plant's errors of the branch its value is meant for (a mapping: a spec; else a
    name), with the branch's name taken out of the path."""
    out = []
    for err in errors:
        loc = tuple(err["loc"])
        for branch in (_NAME_BRANCH, _SPEC_BRANCH):
            if branch in loc:
                k = loc.index(branch)
                mapping = isinstance(err.get("input"), dict) or k + 1 < len(loc)
                if (branch == _SPEC_BRANCH) != mapping:
                    break
                err = {**err, "loc": loc[:k] + loc[k + 1:]}
                if branch == _NAME_BRANCH and err["type"] in ("string_type",
                                                              "string_pattern_mismatch"):
                    err = {**err, "type": "value_error", "ctx": {"error": (
                        f"expected a plant's name (e.g. double_integrator, or "
                        f"package.module:ClassName) or a mapping {{use, params, "
                        f"integrator}}; got {_got(err.get('input'))}")}}
                out.append(err)
                break
        else:
            out.append(err)
    return out


def _problem(err: ErrorDetails) -> Problem:
    """One pydantic error as a Problem: tag-free path, and a message naming what was expected."""
    loc = tuple(err["loc"])
    kind, ctx, value = err["type"], err.get("ctx", {}), err.get("input")
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tags = ", ".join(_TAGGED.get(str(loc[0]), ()))
        path = format_path((*loc, "kind"))
        if kind == "union_tag_not_found":
            return Problem(path, f"missing; expected kind: one of {tags}")
        return Problem(path, f"unknown kind {ctx.get('tag')!r}; expected one of {tags}")
    model = _section(loc[:-1])
    if len(loc) >= 2 and loc[0] in _TAGGED and loc[1] in _TAGGED[str(loc[0])]:
        loc = (loc[0], *loc[2:])  # ('task', 'formation', 'alpha') -> task.alpha
    elif len(loc) >= 3 and loc[0] == "faults" and loc[2] in FAULT_KINDS:
        loc = (*loc[:2], *loc[3:])  # ('faults', 0, 'delay', 'ticks') -> faults[0].ticks
    key_error = bool(loc) and loc[-1] == "[key]"  # pydantic's marker for a bad mapping key
    if key_error:
        loc = loc[:-1]
    path = format_path(loc)
    field = str(loc[-1]) if loc else ""
    if kind == "missing" and loc and isinstance(loc[-1], int) and isinstance(value, list):
        # A point with too few numbers: pydantic reports each absent position.
        return Problem(format_path(loc[:-1]), f"expected 2 numbers [x, y], got {len(value)}")
    if kind == "missing":
        info = model.model_fields.get(field) if model else None
        extra = f": {info.description.rstrip('.')}" if info and info.description else ""
        return Problem(path, f"required field is missing{extra}")
    if kind == "extra_forbidden":
        names = list(model.model_fields) if model else []
        close = difflib.get_close_matches(field, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        where = f"; expected one of: {', '.join(names)}" if names else ""
        return Problem(path, f"unknown key {field!r}{hint}{where}")
    if kind in ("model_attributes_type", "model_type", "dict_type"):
        return Problem(path, f"expected a mapping, got {_got(value)}")
    if kind == "string_pattern_mismatch":
        info = model.model_fields.get(field) if model else None
        expected = info.description.rstrip(".") if info and info.description else ctx["pattern"]
        return Problem(path, f"expected {expected}; got {_got(value)}")
    if kind in ("too_long", "too_short") and ctx.get("field_type") == "Tuple":
        n = ctx.get("max_length", ctx.get("min_length"))
        return Problem(path, f"expected {n} numbers [x, y], got {ctx.get('actual_length')}")
    if kind == "value_error":  # our own validators write whole sentences
        return Problem(path, str(ctx.get("error", err["msg"])))
    message = err["msg"]
    if kind in ("float_type", "float_parsing"):
        message = "expected a number"
    if isinstance(value, bool) and kind in ("float_type", "int_type", "string_type"):
        message += " (YAML reads unquoted yes/no/on/off/true/false as booleans)"
    if kind == "string_type" and isinstance(value, int | float) and not isinstance(value, bool):
        message += " (quote it in YAML, e.g. '7')"
    if key_error:
        message = f"bad key: {message}"
    return Problem(path, f"{message}; got {_got(value)}")
