"""Hostile scenario files: only ScenarioErrors, each naming a field or a file position;
`tether run` on them exits 2, one line per problem, and starts and creates nothing.

The loader is fuzzed in-process with many examples (arbitrary bytes, text and
nested structures; mutations of the paper scenarios); `tether run` gets a few
dozen hostile files as a subprocess, a handful of them drawn by hypothesis.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proctools import leftovers, tether_processes
from scenkit import PAPER_NAMES, paper
from tether_core.errors import Problem, ScenarioError
from tether_schemas.loading import MAX_FILE_BYTES, parse_scenario, read_document, validate_file
from tether_schemas.scenario import Scenario

PAPER = {name: paper(name) for name in PAPER_NAMES}
FAULTY = copy.deepcopy(PAPER["unicycle_rendezvous"])
FAULTY.update(
    faults=[
        {"kind": "drop_messages", "agent": "r1", "channel": "sensor", "probability": 0.5,
         "from": 1.0, "to": 3.0},
        {"kind": "delay", "agent": "r3", "ticks": 4, "from": 1.0, "to": 2.0},
        {"kind": "partition", "agents": ["r4", "r5"], "from": 2.0, "to": 2.6},
        {"kind": "kill_agent", "agent": "r2", "at": 1.0},
    ],
    noise={"range_std": 0.01, "bearing_std": 0.005},
    lockstep={"deadline": 2.0, "on_miss": "hold"},
)
DOCS = [*PAPER.values(), FAULTY]
# A problem without a field path is about the whole file; these are all of them.
WHOLE_FILE = re.compile(
    r"^(file not found|is a directory|cannot read the file: |file is larger than |binary file |"
    r"not UTF-8 text: byte 0x[0-9a-f]{2} at line \d+ |the document is |"
    r"(YAML|JSON) nested |the document expands to more than |the document refers to itself |"
    r"(YAML|JSON) value error: |JSON syntax error: duplicate key |"
    r"(YAML|YAML syntax|JSON syntax) error at line \d+, column \d+: )"
)
_TOKEN = re.compile(r'(?:^|\.)([A-Za-z0-9_-]+)|\[(-?\d+)\]|\[("(?:[^"\\]|\\.)*")\]')


def tokens(path: str) -> list[str | int]:
    """`agents[3].start` -> ['agents', 3, 'start'] (the inverse of checks.format_path)."""
    out: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        assert m and m.end() > pos, f"{path!r} is not a field path (at {pos})"
        name, index, quoted = m.groups()
        out.append(name if name is not None else int(index) if index else json.loads(quoted))
        pos = m.end()
    return out


def lookup(node: object, token: str | int) -> tuple[bool, object]:
    if isinstance(node, list) and isinstance(token, int):
        return token < len(node), node[token] if token < len(node) else None
    if isinstance(node, dict):
        for key, value in node.items():  # pydantic names non-string keys by str(key)
            if key == token or str(key) == str(token):
                return True, value
    return False, None


def names_a_field(doc: object, path: str) -> bool:
    """The path leads into ``doc``, or to a missing key of a mapping that is in it."""
    node = doc
    for k, token in enumerate(parts := tokens(path)):
        found, node = lookup(node, token)
        if not found:
            return k == len(parts) - 1
    return True


def check_problems(problems: list[Problem], doc: object | None) -> None:
    """Non-empty one-line messages, each naming a field of ``doc`` or the whole file."""
    assert problems
    for p in problems:
        assert p.message and "\n" not in str(p) and "\r" not in str(p), p
        if p.path and doc is None:  # found while parsing (a duplicate key): where it is
            assert re.search(r"\bline \d+\b", p.message), p
        elif p.path:
            assert names_a_field(doc, p.path), (p, doc)
        else:
            assert WHOLE_FILE.match(p.message), p


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


def problems_of_file(path: Path) -> list[Problem]:
    """validate_file's problems; anything but a ScenarioError escapes and fails the test."""
    problems = validate_file(path)
    if problems:
        try:
            doc: object = read_document(path)
        except ScenarioError:
            doc = None  # the file did not parse: only whole-file problems
        check_problems(problems, doc)
    return problems


# -- (a) arbitrary input ----------------------------------------------------------------

yaml_scalars = (st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12)
                | st.sampled_from(["agents", "time", "kind", "formation", "rendezvous", "1e400",
                                   ".nan", "r0", "start", "&a", "*a", "!!binary", "~"]))
structures = st.recursive(
    yaml_scalars,
    lambda inner: st.lists(inner, max_size=5)
    | st.dictionaries(st.text(max_size=8) | st.sampled_from(list(FAULTY)) | st.integers(),
                      inner, max_size=5),
    max_leaves=30,
)
suffixes = st.sampled_from([".yaml", ".json", ".yml", ""])


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(raw=st.binary(max_size=300), suffix=suffixes)
def test_any_bytes_give_problems_never_a_crash(scratch: Path, raw: bytes, suffix: str) -> None:
    f = scratch / f"bytes{suffix}"
    f.write_bytes(raw)
    problems_of_file(f)


yaml_text = st.lists(
    st.sampled_from(["name: x", "time:", "  dt: 0.1", "- ", "[", "]", "{", "}", ": ", ",", "&a ",
                     "*a", "<<: *a", "? ", "!!python/object:os.system", "\t", "'", '"', "#", "|",
                     "---", "...", "%YAML 1.1", ".inf", "-.nan", "1e400", "0x1F", "agents: [",
                     "\ufeff", "\u2028", "\x85", "\x1b", "kind: formation", "\n", "\n  "])
    | st.text(max_size=8),
    max_size=25,
).map("".join)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(text=yaml_text, suffix=suffixes)
def test_any_text_gives_problems_never_a_crash(scratch: Path, text: str, suffix: str) -> None:
    f = scratch / f"text{suffix}"
    f.write_text(text, encoding="utf-8")
    problems_of_file(f)


@settings(max_examples=150)
@given(data=structures, as_json=st.booleans())
def test_any_structure_gives_problems_naming_fields(scratch: Path, data: object,
                                                   as_json: bool) -> None:
    f = scratch / ("doc.json" if as_json else "doc.yaml")
    if as_json:
        if isinstance(data, dict):
            data = {str(k): v for k, v in data.items()}
        f.write_text(json.dumps(data), encoding="utf-8")  # NaN: a JSON extension, refused too
    else:
        f.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")
    problems_of_file(f)


@settings(max_examples=150)
@given(section=st.sampled_from(sorted(FAULTY)), data=structures)
def test_any_section_content_gives_problems_naming_it(section: str, data: object) -> None:
    doc = copy.deepcopy(FAULTY)
    doc[section] = data
    try:
        parse_scenario(doc)
    except ScenarioError as e:
        check_problems(e.problems, doc)


# -- (b) mutations of the paper scenarios -------------------------------------------------

BAD_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 10**30, 2**64, -1, -0.5, 0, 0.0,
              [], {}, "", "x", None, True, "0.1", [1.0] * 7, [math.nan, 0.0], {"kind": "x"}]


def locations(node: object, loc: tuple[str | int, ...] = ()) -> Iterator[tuple[str | int, ...]]:
    yield loc
    children = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in children:
        yield from locations(value, (*loc, key))


def parent_of(doc: Any, loc: tuple[str | int, ...]) -> Any:
    for part in loc[:-1]:
        doc = doc[part]
    return doc


@st.composite
def mutants(draw: st.DrawFn) -> tuple[dict[str, Any], tuple[str | int, ...], str]:
    """A paper scenario with one leaf replaced, one key added, or one entry deleted."""
    doc = copy.deepcopy(draw(st.sampled_from(DOCS)))
    doc["time"]["duration"] = 5.0  # placement is the slow part; keep any valid one quick
    loc = draw(st.sampled_from([x for x in locations(doc) if x]))
    op = draw(st.sampled_from(["replace", "replace", "add", "delete"]))
    parent = parent_of(doc, loc)
    if op == "replace":
        parent[loc[-1]] = copy.deepcopy(draw(st.sampled_from(BAD_VALUES) | yaml_scalars))
    elif op == "delete":
        del parent[loc[-1]]
    else:
        target = parent[loc[-1]]
        if not isinstance(target, dict):
            op, target, loc = "add", parent if isinstance(parent, dict) else doc, loc[:-1]
        key = draw(st.sampled_from(["colour", "Kind", "alpha ", "start", "extra"]))
        if key in target:
            key += "_x"
        target[key] = draw(yaml_scalars)
        loc = (*loc, key) if target is not doc else (key,)
    return doc, loc, op


def under(path: str, loc: tuple[str | int, ...]) -> bool:
    """``path`` is ``loc``, inside it, or names its enclosing section."""
    got = tokens(path)
    return got[: len(loc)] == list(loc) or (bool(got) and got == list(loc[: len(got)]))


@settings(max_examples=300)
@given(mutant=mutants())
def test_mutated_paper_scenarios(mutant: tuple[dict[str, Any], tuple[str | int, ...], str],
                                 ) -> None:
    """Valid, or problems that name fields of the file; a broken schema names the spot."""
    doc, loc, op = mutant
    try:
        parse_scenario(copy.deepcopy(doc))
    except ScenarioError as e:
        check_problems(e.problems, doc)
        try:
            Scenario.model_validate(doc)
        except ValueError:  # the mutation broke the schema: it is named, or what holds it
            section = loc[:-1] or loc  # e.g. a deleted time.dt is missing; a short point
            assert any(under(p.path, section) for p in e.problems), (
                op, loc, [str(p) for p in e.problems])


# -- (c) `tether run` on hostile files ----------------------------------------------------


def hostile_files(d: Path) -> dict[str, Path]:
    """Name -> a file (or non-file) that `tether run` must refuse."""
    base = PAPER["unicycle_rendezvous"]
    out: dict[str, Path] = {}

    def put(name: str, content: str | bytes) -> None:
        path = d / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        out[name] = path

    def doc(name: str, **changes: Any) -> None:
        data = copy.deepcopy(base)
        for dotted, value in changes.items():
            *head, last = dotted.split("__")
            node = data
            for part in head:
                node = node[int(part)] if isinstance(node, list) else node[part]
            node[last] = value
        put(name, yaml.safe_dump(data))

    put("syntax.yaml", "name: [unclosed\ntime: {dt: 0.1\n")
    put("syntax.json", '{"name": "x",, }')
    put("binary.yaml", bytes(range(256)) * 8)
    put("not_utf8.yaml", b"name: caf\xe9\n")
    put("empty.yaml", "")
    put("list.yaml", "- 1\n- 2\n")
    put("deep.yaml", "name: " + "[" * 3000 + "]" * 3000 + "\n")
    put("deep.json", "[" * 200000 + "]" * 200000)
    put("alias_bomb.yaml", "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + chr(ord(c) - 1)] * 10)}]\n" for c in "bcdefghij"))
    put("recursive.yaml", "name: &x [*x]\n")
    put("huge.yaml", "# " + "x" * (MAX_FILE_BYTES + 10) + "\n")
    put("python_tag.yaml", "name: !!python/object/apply:os.system [touch /tmp/pwned]\n")
    doc("wrong_types.yaml", time={"dt": "0.1", "duration": True}, seed=[1])
    doc("unknown_keys.yaml", colour="red", world__colour="blue", agents__0__colour=1)
    doc("not_finite.yaml", time__dt=math.nan, world__workspace_radius=math.inf,
        task__goal=[-math.inf, 0.0])
    doc("absurd.yaml", time__duration=1e308, world__workspace_radius=1e308, task__alpha=1e-308,
        task__gain_linear=1e308, agents=[{"id": f"r{k}", "dynamics": "unicycle"}
                                         for k in range(10_001)])
    doc("infeasible.yaml", placement={"kind": "random", "radius": 0.05, "max_attempts": 3},
        agents=[{"id": f"r{k}", "dynamics": "unicycle"} for k in range(6)])
    doc("missing_keys.yaml", task={"kind": "rendezvous"}, agents=[{"id": "r0"}])
    (d / "a_directory.yaml").mkdir()
    out["a_directory.yaml"] = d / "a_directory.yaml"
    out["missing.yaml"] = d / "missing.yaml"
    out["under_a_file.yaml"] = d / "empty.yaml" / "x.yaml"  # ENOTDIR
    (d / "loop.yaml").symlink_to(d / "loop.yaml")  # ELOOP, which even root cannot read
    out["loop.yaml"] = d / "loop.yaml"
    if os.geteuid() != 0:  # root reads files whatever their mode
        put("unreadable.yaml", yaml.safe_dump(base))
        (d / "unreadable.yaml").chmod(0)
    return out


def run_refused(path: Path, cwd: Path, out: Path) -> None:
    """`tether run` exits 2 with validate's problems, one per line; nothing is created."""
    expected = [f"{path}: {p}" for p in validate_file(path)]
    result = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", str(path),
                             "--out", str(out)], capture_output=True, text=True, cwd=cwd,
                            timeout=120, env=os.environ | {"COLUMNS": "80"})
    assert result.returncode == 2, (path.name, result.stderr)
    assert "Traceback" not in result.stderr and result.stdout == ""
    assert expected and result.stderr.splitlines() == expected, path.name
    assert not out.exists() and not (cwd / "runs").exists(), path.name


# Each kind of fault once through the CLI (~0.6 s each); all of them in-process.
THROUGH_THE_CLI = ("syntax.yaml", "binary.yaml", "huge.yaml", "deep.yaml", "alias_bomb.yaml",
                   "wrong_types.yaml", "not_finite.yaml", "absurd.yaml", "infeasible.yaml",
                   "a_directory.yaml", "missing.yaml", "loop.yaml", "unreadable.yaml")


def test_hostile_files_give_problems(tmp_path: Path) -> None:
    for name, path in hostile_files(tmp_path).items():
        assert problems_of_file(path), name


def test_tether_run_refuses_hostile_files(tmp_path: Path) -> None:
    files = hostile_files(tmp_path)
    before = set(tether_processes())
    with ThreadPoolExecutor(max_workers=2) as pool:  # two cores
        jobs = {name: pool.submit(run_refused, path, tmp_path, tmp_path / f"out-{k}")
                for k, (name, path) in enumerate(sorted(files.items()))
                if name in THROUGH_THE_CLI}
        for job in jobs.values():
            job.result()
    assert leftovers(tmp_path) == []
    assert set(tether_processes()) <= before
    assert not Path("/tmp/pwned").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {*files} - {"missing.yaml", "under_a_file.yaml"})


@settings(max_examples=4, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutant=mutants())
def test_tether_run_refuses_mutants(tmp_path: Path,
                                    mutant: tuple[dict[str, Any], tuple[str | int, ...], str],
                                    ) -> None:
    doc, _, _ = mutant
    try:
        parse_scenario(copy.deepcopy(doc))
    except ScenarioError:
        pass
    else:
        return  # a valid mutant would run: not this test's business
    d = Path(tempfile.mkdtemp(dir=tmp_path))
    path = d / "mutant.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    run_refused(path, d, d / "out")
    assert leftovers(d) == []
