"""The scenario file: pydantic models, cross-field checks, and reading files safely.

`formation_doc` and `rendezvous_doc` are small valid scenarios that the tests
mutate; test_placement.py and test_cli_validate.py import them too.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from tether_core.errors import PlacementError, Problem, ScenarioError, ScenarioInvalid
from tether_schemas import (
    MAX_TICKS,
    Scenario,
    check_scenario,
    format_path,
    load_scenario,
    parse_scenario,
    read_document,
    scenario_json_schema,
    validate_file,
)
from tether_schemas.loading import MAX_FILE_BYTES

BAD = Path(__file__).parent / "data" / "bad"


def formation_doc(n: int = 4, starts: bool = True) -> dict[str, Any]:
    """n single integrators on a line shape (1 m apart), chained by desired edges."""
    ids = [f"a{i}" for i in range(n)]
    agents: list[dict[str, Any]] = [{"id": a, "dynamics": "single_integrator"} for a in ids]
    if starts:
        for i, a in enumerate(agents):
            a["start"] = [0.9 * i - 1.5, 0.5]
    return {
        "name": "line-formation",
        "seed": 3,
        "time": {"dt": 0.1, "duration": 5.0},
        "world": {"workspace_radius": 10.0, "sensing_radius": 2.0, "obstacles": [[3.0, 3.0]]},
        "task": {
            "kind": "formation",
            "shape": {a: [float(i), 0.0] for i, a in enumerate(ids)},
            "edges": [[ids[i], ids[i + 1]] for i in range(n - 1)],
        },
        "agents": agents,
        "placement": {"kind": "random", "radius": 3.0},
    }


def rendezvous_doc(n: int = 6, starts: bool = True) -> dict[str, Any]:
    """n unicycles on a line 0.8 m apart (a connected start), r0 informed."""
    agents: list[dict[str, Any]] = [{"id": f"r{i}", "dynamics": "unicycle"} for i in range(n)]
    if starts:
        for i, a in enumerate(agents):
            a["start"] = [0.8 * i - 2.0, 1.0, 0.1 * i]
    return {
        "name": "rendezvous",
        "seed": 1,
        "time": {"dt": 0.1, "duration": 10.0},
        "world": {"workspace_radius": 5.0, "sensing_radius": 2.0},
        "task": {"kind": "rendezvous", "informed": ["r0"]},
        "agents": agents,
        "placement": {"kind": "random", "radius": 3.0},
    }


def problems_of(data: object) -> list[Problem]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value.problems


def paths_of(data: object) -> list[str]:
    return [p.path for p in problems_of(data)]


def only_problem(data: object) -> Problem:
    problems = problems_of(data)
    assert len(problems) == 1, problems
    return problems[0]


# -- valid files ------------------------------------------------------------------------


def test_valid_formation_fills_defaults() -> None:
    s = parse_scenario(formation_doc())
    assert s.task.kind == "formation"
    assert (s.task.alpha, s.task.gain, s.task.tolerance) == (1.5, 1.0, 1e-3)
    assert (s.task.collision_buffer, s.task.connectivity_buffer) == (0.4, 0.4)
    assert s.time.realtime == 0.0 and s.time.ticks == 50
    assert s.agent_ids == ("a0", "a1", "a2", "a3")
    assert s.index_of("a2") == 2
    with pytest.raises(KeyError):
        s.index_of("nobody")
    starts = s.starts_array()
    assert starts.shape == (4, 3) and starts.dtype == np.float64
    assert np.all(starts[:, 2] == 0.0)


def test_valid_rendezvous_fills_defaults() -> None:
    s = parse_scenario(rendezvous_doc())
    t = s.task
    assert t.kind == "rendezvous"
    assert (t.goal, t.goal_heading, t.alpha, t.epsilon) == ((0.0, 0.0), 0.0, 1.2, 0.05)
    assert (t.gain_linear, t.gain_angular, t.tolerance, t.heading_mode) == (1.0, 2.0, 0.05, "paper")
    assert s.starts_array()[3, 2] == pytest.approx(0.3)
    assert s.lockstep.deadline > 0 and s.lockstep.on_miss == "hold"


def test_starts_array_needs_a_resolved_scenario() -> None:
    s = Scenario.model_validate(formation_doc(starts=False))  # validated, not resolved
    with pytest.raises(ValueError, match="no resolved start"):
        s.starts_array()


def test_resolved_scenario_round_trips_through_json() -> None:
    """scenario.json of a run directory loads back to the same scenario."""
    s = parse_scenario(formation_doc(starts=False))
    again = parse_scenario(json.loads(json.dumps(s.model_dump(mode="json"))))
    assert again == s


def test_models_are_frozen() -> None:
    s = parse_scenario(formation_doc())
    with pytest.raises(ValueError):
        s.seed = 4  # type: ignore[misc]


# -- time -------------------------------------------------------------------------------


def test_duration_must_be_whole_number_of_steps() -> None:
    doc = formation_doc()
    doc["time"] = {"dt": 0.1, "duration": 1.05}
    p = only_problem(doc)
    assert p.path == "time.duration"
    assert "duration 1.05 is not a whole number of steps of dt 0.1" in p.message


@pytest.mark.parametrize(
    ("time", "needle"),
    [
        ({"dt": 0.1, "duration": 0.01}, "shorter than one step"),
        ({"dt": 1e-4, "duration": 1000.0}, f"at most {MAX_TICKS}"),
        ({"dt": 0.0, "duration": 1.0}, "greater than 0"),
        ({"dt": 0.1, "duration": -1.0}, "greater than 0"),
        ({"dt": 0.1, "duration": 1.0, "realtime": -1}, "greater than or equal to 0"),
    ],
)
def test_time_bounds(time: dict[str, float], needle: str) -> None:
    doc = formation_doc()
    doc["time"] = time
    assert needle in " ".join(p.message for p in problems_of(doc))


@settings(max_examples=100)
@given(ticks=st.integers(1, MAX_TICKS), dt=st.sampled_from([0.1, 0.05, 0.01, 0.02, 0.001, 0.3]))
def test_whole_durations_are_accepted(ticks: int, dt: float) -> None:
    doc = formation_doc()
    doc["time"] = {"dt": dt, "duration": ticks * dt}
    doc["agents"] = doc["agents"][:1]
    doc["task"] = {"kind": "formation", "shape": {"a0": [0, 0]}}
    assert Scenario.model_validate(doc).time.ticks == ticks


# -- schema errors ----------------------------------------------------------------------


def _yaml_problems(tmp_path: Path, text: str) -> list[Problem]:
    f = tmp_path / "s.yaml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.source == str(f)
    return info.value.problems


@pytest.mark.parametrize("bad", [".nan", ".inf", "-.inf", ".NaN", "1.0e+999"])
def test_not_finite_numbers_are_rejected(tmp_path: Path, bad: str) -> None:
    doc = yaml.safe_dump(rendezvous_doc()).replace("duration: 10.0", f"duration: {bad}")
    doc = doc.replace("workspace_radius: 5.0", f"workspace_radius: {bad}")
    problems = _yaml_problems(tmp_path, doc)
    assert [p.path for p in problems] == ["time.duration", "world.workspace_radius"]
    assert all("finite" in p.message for p in problems)


def test_not_finite_inside_points(tmp_path: Path) -> None:
    doc = rendezvous_doc()
    doc["world"]["obstacles"] = [[0.0, float("nan")]]
    doc["task"]["goal"] = [float("inf"), 0.0]
    doc["agents"][2]["start"] = [0.0, 0.0, float("-inf")]
    assert paths_of(doc) == ["world.obstacles[0][1]", "task.goal[0]", "agents[2].start[2]"]


@pytest.mark.parametrize(
    ("where", "path"),
    [
        ((), "colour"),
        (("time",), "time.colour"),
        (("world",), "world.colour"),
        (("task",), "task.colour"),
        (("agents", 2), "agents[2].colour"),
        (("placement",), "placement.colour"),
    ],
)
@pytest.mark.parametrize("make", [formation_doc, rendezvous_doc])
def test_unknown_keys_are_rejected_at_every_level(
    make: Any, where: tuple[str | int, ...], path: str
) -> None:
    doc = make()
    node: Any = doc
    for part in where:
        node = node[part]
    node["colour"] = "blue"
    p = only_problem(doc)
    assert p.path == path
    assert "unknown key 'colour'" in p.message and "expected one of" in p.message


def test_unknown_key_suggests_the_right_one() -> None:
    doc = formation_doc()
    doc["time"]["durration"] = doc["time"].pop("duration")
    problems = problems_of(doc)
    by_path = {p.path: p.message for p in problems}
    assert "did you mean 'duration'?" in by_path["time.durration"]
    assert by_path["time.duration"].startswith("required field is missing")


@pytest.mark.parametrize(
    ("drop", "path"),
    [(("name",), "name"), (("world", "sensing_radius"), "world.sensing_radius"),
     (("task", "shape"), "task.shape"), (("agents",), "agents"),
     (("placement", "radius"), "placement.radius")],
)
def test_missing_required_fields(drop: tuple[str, ...], path: str) -> None:
    doc = formation_doc()
    node: Any = doc
    for part in drop[:-1]:
        node = node[part]
    del node[drop[-1]]
    p = only_problem(doc)
    assert (p.path, p.message.split(":")[0]) == (path, "required field is missing")


def test_task_kind_errors_and_tag_free_paths() -> None:
    doc = formation_doc()
    doc["task"]["kind"] = "flocking"
    p = only_problem(doc)
    assert p.path == "task.kind" and "'flocking'" in p.message and "formation" in p.message
    del doc["task"]["kind"]
    assert only_problem(doc).path == "task.kind"
    doc = formation_doc()
    doc["task"]["alpha"] = -1
    doc["placement"]["max_attempts"] = 0
    assert paths_of(doc) == ["task.alpha", "placement.max_attempts"]


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("id", "a/b", "letters, digits"),
        ("id", "x*", "letters, digits"),
        ("id", "", "letters, digits"),
        ("id", "a" * 65, "letters, digits"),
        ("id", 7, "quote it"),
        ("dynamics", "bicycle", "single_integrator"),
        ("start", [1.0], "at least 2"),
        ("start", [True, 0.0], "booleans"),
        ("start", ["1", 0.0], "expected a number"),
    ],
)
def test_agent_field_errors(field: str, value: object, needle: str) -> None:
    doc = formation_doc()
    doc["agents"][1][field] = value
    problems = [p for p in problems_of(doc) if p.path.startswith("agents[1]")]
    assert problems and problems[0].path.startswith(f"agents[1].{field}")
    assert needle in problems[0].message


@pytest.mark.parametrize("name", ["-leading-dash", "has space", "a/b", "", "x" * 65, "..", "ü"])
def test_scenario_name_pattern(name: str) -> None:
    doc = formation_doc()
    doc["name"] = name
    assert only_problem(doc).path == "name"


def test_points_need_two_numbers() -> None:
    doc = formation_doc()
    doc["world"]["obstacles"] = [[1.0, 2.0, 3.0]]
    doc["task"]["shape"]["a0"] = [1.0]
    doc["task"]["shape"]["a1"] = []
    problems = problems_of(doc)
    assert [p.path for p in problems] == ["world.obstacles[0]", "task.shape.a0", "task.shape.a1"]
    assert [p.message for p in problems] == [
        f"expected 2 numbers [x, y], got {n}" for n in (3, 1, 0)]


def test_wrong_section_types() -> None:
    doc = formation_doc()
    doc["time"] = [1, 2]
    doc["seed"] = -1
    doc["agents"] = []
    by_path = {p.path: p.message for p in problems_of(doc)}
    assert by_path["time"].startswith("expected a mapping, got a list")
    assert "greater than or equal to 0" in by_path["seed"]
    assert "at least 1" in by_path["agents"]


# -- cross-field checks -----------------------------------------------------------------


def _set(doc: dict[str, Any], path: tuple[Any, ...], value: object) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    node: Any = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return doc


F, R = formation_doc(), rendezvous_doc()
CASES = [
    (_set(F, ("agents", 2, "id"), "a1"), "agents[2].id", "already used by agents[1]"),
    (_set(F, ("task", "edges", 1), ["a1", "zz"]), "task.edges[1][1]", "'zz' is not an agent"),
    (_set(F, ("task", "edges", 1), ["a1", "a1"]), "task.edges[1]", "to itself"),
    (_set(F, ("task", "edges", 2), ["a1", "a0"]), "task.edges[2]", "repeats task.edges[0]"),
    (_set(F, ("task", "shape"), {"a0": [0, 0], "a1": [1, 0], "a2": [2, 0]}), "task.shape.a3",
     "no desired position"),
    (_set(F, ("task", "shape", "a7"), [9.0, 9.0]), "task.shape.a7", "'a7' is not an agent"),
    (_set(F, ("task", "shape", "a1"), [0.0, 2.5]), "task.edges[0]",
     "shorter than world.sensing_radius"),
    (_set(F, ("task", "shape", "a3"), [0.0, 0.0]), "task.shape.a3", "same desired position"),
    (_set(F, ("agents", 1, "dynamics"), "unicycle"), "agents[1].dynamics",
     "needs single_integrator agents, got unicycle"),
    (_set(F, ("agents", 1, "start"), [0.0, 0.5, 0.0]), "agents[1].start",
     "expected 2 numbers [x, y] for a single_integrator, got 3"),
    (_set(F, ("task", "collision_buffer"), 2.0), "task.collision_buffer",
     "smaller than world.sensing_radius"),
    (_set(F, ("task", "connectivity_buffer"), 2.5), "task.connectivity_buffer",
     "smaller than world.sensing_radius"),
    (_set(F, ("world", "obstacles"), [[10.0, 0.0]]), "world.obstacles[0]",
     "outside the workspace"),
    (_set(F, ("agents", 0, "start"), [-10.5, 0.5]), "agents[0].start", "outside the workspace"),
    (_set(F, ("world", "obstacles"), [[1.0, 1.0], [-1.5, 0.5]]), "agents[0].start",
     "on obstacle world.obstacles[1]"),
    (_set(F, ("agents", 3, "start"), [3.0, -2.0]), "task.edges[2]",
     "initial graph contains the desired graph"),
    (_set(R, ("agents", 0, "dynamics"), "single_integrator"), "agents[0].dynamics",
     "needs unicycle agents"),
    (_set(R, ("agents", 4, "start"), [0.0, 0.0]), "agents[4].start",
     "expected 3 numbers [x, y, theta] for a unicycle, got 2"),
    (_set(R, ("task", "informed"), ["r9"]), "task.informed[0]", "'r9' is not an agent"),
    (_set(R, ("task", "informed"), ["r0", "r0"]), "task.informed[1]", "already listed"),
    (_set(R, ("task", "goal"), [5.0, 0.0]), "task.goal", "outside the workspace"),
    (_set(R, ("task", "collision_buffer"), 4.0), "task.collision_buffer",
     "smaller than world.sensing_radius"),
    (_set(R, ("agents", 5, "start"), [3.0, -3.0, 0.0]), "agents[5].start", "Assumption 1"),
]


@pytest.mark.parametrize(("doc", "path", "needle"), CASES, ids=[c[1] for c in CASES])
def test_each_cross_field_problem_has_its_path(doc: dict[str, Any], path: str,
                                               needle: str) -> None:
    problems = problems_of(doc)
    assert path in [p.path for p in problems], problems
    message = next(p.message for p in problems if p.path == path)
    assert needle in message


def test_collision_buffer_must_be_smaller_than_the_workspace() -> None:
    doc = _set(F, ("world", "workspace_radius"), 1.5)
    doc = _set(doc, ("world", "sensing_radius"), 3.0)
    doc = _set(doc, ("task", "collision_buffer"), 2.0)
    assert "task.collision_buffer" in paths_of(doc)


def test_two_agents_on_one_point() -> None:
    doc = _set(R, ("agents", 3, "start"), [-1.2, 1.0, 2.0])  # where agents[1] starts
    p = only_problem(doc)
    assert p.path == "agents[3].start" and "agents[1] ('r1')" in p.message


def test_missing_start_without_placement() -> None:
    doc = formation_doc()
    del doc["placement"]
    del doc["agents"][2]["start"]
    p = only_problem(doc)
    assert p.path == "agents[2].start" and "no placement" in p.message


def test_placement_disk_outside_the_workspace() -> None:
    doc = _set(formation_doc(starts=False), ("placement", "center"), [14.0, 0.0])
    p = only_problem(doc)
    assert p.path == "placement.center" and "does not reach" in p.message


def test_ticks_times_agents_bound() -> None:
    doc = formation_doc(n=60)
    doc["time"] = {"dt": 0.001, "duration": 1000.0}
    assert "time.duration" in paths_of(doc)


def test_rendezvous_with_two_informed_components_is_fine() -> None:
    doc = rendezvous_doc()
    doc["agents"][5]["start"] = [3.0, -3.0, 0.0]
    doc["task"]["informed"] = ["r0", "r5"]
    assert parse_scenario(doc).task.informed == ["r0", "r5"]


def test_several_problems_are_reported_together() -> None:
    doc = formation_doc()
    doc["agents"][1]["id"] = "a0"
    doc["agents"][2]["dynamics"] = "unicycle"
    doc["task"]["edges"].append(["a3", "a3"])
    doc["world"]["obstacles"] = [[20.0, 0.0]]
    paths = paths_of(doc)
    for path in ("agents[1].id", "agents[2].dynamics", "task.edges[3]", "world.obstacles[0]"):
        assert path in paths
    # file order: world before task before agents
    assert paths.index("world.obstacles[0]") < paths.index("task.edges[3]") < paths.index(
        "agents[1].id")


def test_check_scenario_is_empty_for_a_valid_scenario() -> None:
    assert check_scenario(Scenario.model_validate(formation_doc())) == []


def test_format_path() -> None:
    assert format_path(("agents", 3, "start")) == "agents[3].start"
    assert format_path(("task", "edges", 2, 1)) == "task.edges[2][1]"
    assert format_path(("task", "shape", "a b")) == 'task.shape["a b"]'


# -- JSON schema ------------------------------------------------------------------------


def test_json_schema() -> None:
    schema = scenario_json_schema()
    json.dumps(schema)
    defs = schema["$defs"]
    assert isinstance(defs, dict)
    for name in ("TimeConfig", "WorldConfig", "FormationTask", "RendezvousTask", "AgentSpec",
                 "RandomPlacement"):
        model = defs[name]
        assert model["additionalProperties"] is False
        for field, prop in model["properties"].items():
            assert prop.get("description"), f"{name}.{field} has no description"
    assert "discriminator" in json.dumps(schema["properties"])


# -- reading files ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("yaml_syntax.yaml", "YAML syntax error at line 5"),
        ("json_syntax.json", "JSON syntax error at line 3"),
        ("alias_bomb.yaml", "expands to more than"),
        ("top_level_list.yaml", "the document is a list; expected a mapping"),
        ("empty.yaml", "the document is empty"),
        ("duplicate_key.yaml", "duplicate key 'dt' at line 5 (first at line 3)"),
        ("not_utf8.yaml", "not UTF-8"),
        ("binary.yaml", "binary file"),
        ("not_finite.yaml", "finite"),
        ("unknown_keys.yaml", "unknown key"),
        ("several_problems.yaml", "'ghost' is not an agent"),
    ],
)
def test_bad_files(name: str, needle: str) -> None:
    problems = validate_file(BAD / name)
    assert problems, name
    assert any(needle in str(p) for p in problems), problems
    with pytest.raises(ScenarioInvalid) as info:
        load_scenario(BAD / name)
    assert info.value.source == str(BAD / name)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    assert [str(p) for p in validate_file(tmp_path / "nope.yaml")] == ["file not found"]
    assert "is a directory" in str(validate_file(tmp_path)[0])


def test_huge_file_is_refused_before_reading_it(tmp_path: Path) -> None:
    f = tmp_path / "big.yaml"
    with f.open("wb") as out:
        out.truncate(MAX_FILE_BYTES + 10)  # sparse; zeros, but the size check comes first
    assert "larger than 5 MiB" in str(validate_file(f)[0])


def test_endless_file_is_refused() -> None:
    assert "larger than" in str(validate_file("/dev/zero")[0])


def test_recursive_alias_and_deep_nesting(tmp_path: Path) -> None:
    f = tmp_path / "r.yaml"
    f.write_text("name: &x [*x]\n")
    assert "refers to itself" in str(validate_file(f)[0])
    f.write_text("name: " + "[" * 200 + "]" * 200 + "\n")
    assert "nested more than 64 levels" in str(validate_file(f)[0])
    f.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nest" in str(validate_file(f)[0])  # libyaml's limit, or RecursionError without
    j = tmp_path / "deep.json"
    j.write_text("[" * 100000 + "]" * 100000)
    assert "nested" in str(validate_file(j)[0])


def test_json_extension_means_json(tmp_path: Path) -> None:
    f = tmp_path / "s.json"
    f.write_text(yaml.safe_dump(formation_doc()))  # YAML, not JSON
    assert "JSON syntax error" in str(validate_file(f)[0])
    f.write_text(json.dumps(formation_doc()))
    assert load_scenario(f).name == "line-formation"
    f.write_text('{"name": "a", "name": "b"}')
    assert "duplicate key 'name'" in str(validate_file(f)[0])


def test_yaml_reads_json_and_unsafe_tags_are_refused(tmp_path: Path) -> None:
    f = tmp_path / "s.yml"
    f.write_text(json.dumps(formation_doc()))
    assert validate_file(f) == []
    f.write_text("name: !!python/object/apply:os.system [echo hi]\n")
    assert "YAML error" in str(validate_file(f)[0])


def test_read_document_returns_the_mapping(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(formation_doc()))
    assert read_document(f) == formation_doc()
    f.write_text("[1, 2]\n")
    with pytest.raises(ScenarioInvalid):
        read_document(f)


def test_placement_failure_names_the_file(tmp_path: Path) -> None:
    doc = formation_doc(n=20, starts=False)
    doc["placement"]["radius"] = 0.2
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(PlacementError) as info:
        load_scenario(f)
    assert info.value.source == str(f)
    assert info.value.lines()[0].startswith(f"{f}: placement: ")


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 10) | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                  max_size=4),
    max_leaves=20,
)


@settings(max_examples=100)
@given(
    garbage=json_values,
    key=st.sampled_from(["name", "time", "world", "task", "agents", "placement", "seed"]),
)
def test_any_input_gives_problems_never_a_crash(garbage: object, key: str) -> None:
    """Whatever sits in a field, the result is a scenario or a ScenarioError."""
    doc: dict[str, Any] = formation_doc()
    doc[key] = garbage
    try:
        parse_scenario(doc)
    except ScenarioError as e:
        assert e.problems and all(isinstance(p.message, str) and p.message for p in e.problems)


def test_pure_python_yaml_loader_gives_the_same_kind_of_answers(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Where PyYAML is built without libyaml, the fallback loader must be as safe."""
    from tether_schemas import loading

    monkeypatch.setattr(loading, "_YamlLoader", yaml.SafeLoader)
    for f in BAD.iterdir():
        assert validate_file(f), f.name
    deep = tmp_path / "deep.yaml"
    deep.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nested too deeply" in str(validate_file(deep)[0])
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(formation_doc()))
    assert validate_file(good) == []
