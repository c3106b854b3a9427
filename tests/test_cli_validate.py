"""`tether validate` and `tether schema`: output, exit codes, and never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from test_scenario_schema import formation_doc, rendezvous_doc
from tether_cli import main as cli
from tether_schemas import scenario_json_schema

BAD = Path(__file__).parent / "data" / "bad"
TETHER = Path(sys.executable).parent / "tether"


@pytest.fixture
def good(tmp_path: Path) -> Path:
    f = tmp_path / "good.yaml"
    f.write_text(yaml.safe_dump(formation_doc(starts=False)), encoding="utf-8")
    return f


def test_validate_ok(good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "rv.json"
    other.write_text(json.dumps(rendezvous_doc()), encoding="utf-8")
    assert cli.main(["validate", str(good), str(other)]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == [
        f"{good}: ok (4 agents, 50 ticks, task formation, controllers formation, "
            "plants single_integrator)",
        f"{other}: ok (6 agents, 100 ticks, task rendezvous, controllers rendezvous, "
            "plants unicycle)",
    ]
    assert err == ""


def test_validate_reports_every_problem(capsys: pytest.CaptureFixture[str]) -> None:
    f = BAD / "several_problems.yaml"
    assert cli.main(["validate", str(f)]) == 2
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and len(lines) == 4
    assert f"{f}: task.edges[1][1]: 'ghost' is not an agent; agent ids are a0, a1" in lines
    assert all(line.startswith(f"{f}: ") for line in lines)


def test_one_bad_file_fails_the_lot(good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["validate", str(good), str(BAD / "empty.yaml")]) == 2
    out, err = capsys.readouterr()
    assert "ok" in out and "empty.yaml: the document is empty" in err


@pytest.mark.parametrize("name", sorted(p.name for p in BAD.iterdir()))
def test_every_bad_fixture_exits_2(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["validate", str(BAD / name)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(f"{BAD / name}: ") and "Traceback" not in err


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert capsys.readouterr().err == f"{tmp_path / 'nope.yaml'}: file not found\n"


def test_schema_prints_the_json_schema(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["schema"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out) == scenario_json_schema()
    assert out.startswith('{\n  "')  # indent 2


@pytest.mark.parametrize("argv", [["--help"], ["validate", "--help"], ["schema", "--help"]])
def test_help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: tether")
    if argv == ["--help"]:
        for command in ("validate", "schema", "run"):
            assert command in out


@pytest.mark.parametrize("argv", [[], ["validate"], ["frobnicate"]])
def test_usage_errors_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 2
    assert "usage: tether" in capsys.readouterr().err


def test_run_is_delegated_to_the_orchestrator() -> None:
    spec = cli.MODULE_COMMANDS["run"]
    assert (spec.module, spec.add_arguments, spec.main) == (
        "tether_orchestrator.run_cli", "add_arguments", "main")


def test_a_missing_command_module_is_reported(monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(cli.MODULE_COMMANDS, "later",
                        cli.ModuleCommand("not written yet", "tether_not_written_yet.cli"))
    assert cli.main(["later", "x"]) == 1
    assert "'later' is not available" in capsys.readouterr().err


def test_console_script(good: Path) -> None:
    """The installed `tether` script: exit codes, and problems without a traceback."""
    ok = subprocess.run([str(TETHER), "validate", str(good)], capture_output=True, text=True,
                        timeout=60, check=False)
    assert ok.returncode == 0 and "ok (4 agents" in ok.stdout
    bad = subprocess.run([str(TETHER), "validate", str(good), *map(str, BAD.iterdir())],
                         capture_output=True, text=True, timeout=60, check=False)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr
    assert "unknown key 'colour'" in bad.stderr and "YAML syntax error" in bad.stderr
