"""`tether new-controller NAME [--dir DIR]`: the package it writes validates, runs and
passes its own tests without being installed (DIR/NAME on PYTHONPATH, as the README
says), and bad names or an occupied directory exit 2 without writing anything."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from runkit import ROOT
from tether_cli.main import main


def cli(*args: str, cwd: Path, pythonpath: Path | None = None
        ) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(pythonpath), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_the_template_validates_runs_and_passes_its_tests(tmp_path: Path) -> None:
    made = cli("new-controller", "my-consensus", "--dir", "work", cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    pkg = tmp_path / "work" / "my-consensus"
    assert sorted(p.relative_to(pkg).as_posix() for p in pkg.rglob("*") if p.is_file()) == [
        "README.md", "my_consensus/__init__.py", "my_consensus/law.py", "pyproject.toml",
        "scenario.yaml", "tests/test_law.py"]
    project = tomllib.loads((pkg / "pyproject.toml").read_text())
    assert project["project"]["entry-points"]["tether.controllers"] == {
        "my-consensus": "my_consensus.law:MyConsensus"}
    readme = (pkg / "README.md").read_text()
    for command in ("pip install -e my-consensus", "tether validate my-consensus/scenario.yaml",
                    "tether run my-consensus/scenario.yaml"):
        assert command in readme and command.replace("my-consensus", "work/my-consensus",
                                                     1) in made.stdout, command

    # As the README says, from the directory above, the package on PYTHONPATH.
    work = tmp_path / "work"
    valid = cli("validate", "my-consensus/scenario.yaml", cwd=work, pythonpath=pkg)
    assert valid.returncode == 0, valid.stderr
    assert "controllers my_consensus.law:MyConsensus" in valid.stdout
    ran = cli("run", "my-consensus/scenario.yaml", "--inprocess", "-q", "--out",
              str(tmp_path / "run"), cwd=work, pythonpath=pkg)
    assert ran.returncode == 0, ran.stderr
    assert (tmp_path / "run" / "trajectory.npz").is_file()
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            "--rootdir", str(pkg), "tests"], cwd=pkg,
                           env={**os.environ, "PYTHONPATH": str(pkg)}, capture_output=True,
                           text=True, timeout=120)
    assert tests.returncode == 0, tests.stdout + tests.stderr


def test_help() -> None:
    result = subprocess.run([sys.executable, "-m", "tether_cli.main", "new-controller",
                             "--help"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    assert "NAME" in result.stdout and "--dir" in result.stdout


@pytest.mark.parametrize("name", ["1abc", "my law", "a/b", "", "x" * 65, "class",
                                  "formation", "numpy", "tether"])
def test_bad_names_exit_2_and_write_nothing(tmp_path: Path, name: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["new-controller", name, "--dir", str(tmp_path)]) == 2
    assert "tether new-controller:" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_an_occupied_directory_exits_2(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me\n")
    (tmp_path / "file").write_text("")
    assert main(["new-controller", "mine", "--dir", str(tmp_path)]) == 2
    assert main(["new-controller", "file", "--dir", str(tmp_path)]) == 2
    assert "exists and is not an empty directory" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]
    (tmp_path / "empty").mkdir()  # an empty directory is used
    assert main(["new-controller", "empty", "--dir", str(tmp_path)]) == 0
    assert (tmp_path / "empty" / "empty" / "law.py").is_file()
