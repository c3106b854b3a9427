"""Docs are tested: every code block of README.md and docs/*.md works when pasted.

- ```yaml: scenarios, campaigns and deploy hosts files validate; a fragment validates
  pasted into the paper's scenario it is written for (tests/dockit.py); a controller it
  names by import path is the docs' own python block of that class.
- ```python: compiles, and runs when what it imports is installed.
- ```bash: bash -n; every `tether` and `tether-deploy` command parses with the real
  command's parser, scripts and repository paths exist, and no placeholder is left (a
  synopsis is a ```text block).
- Sessions run as written (in a scratch folder that sees the repository's folders, the
  router's port a free one): docs/debugging.md's pause-step-resume session and its
  replays, whose sample output must match what the commands print.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml

from dockit import (
    LANGUAGES,
    ROOT,
    Block,
    after,
    blocks,
    commands,
    import_paths,
    merged,
    placeholders,
    python_defining,
    repo_paths,
    yaml_kind,
)
from tether_orchestrator.starters import free_port

VENV_BIN = Path(sys.executable).parent
SHELL_BLOCKS = blocks("bash", "sh")


def ids(items: list[Block]) -> list[str]:
    return [b.where for b in items]


def test_every_block_has_a_known_language() -> None:
    unknown = [(b.where, b.lang) for b in blocks() if b.lang not in LANGUAGES]
    assert not unknown


# -- YAML -------------------------------------------------------------------------------


@pytest.fixture
def doc_controllers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder on sys.path (and PYTHONPATH) for the controllers the docs name by path."""
    folder = tmp_path / "pkgs"
    folder.mkdir()
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("PYTHONPATH", str(folder))
    return folder


def provide(folder: Path, doc: Any) -> None:
    """Write each ``use: pkg.mod:Class`` of ``doc`` as module pkg.mod from the docs' own
    python block that defines Class (the README's Consensus, say)."""
    for use in import_paths(doc):
        module, _, cls = use.partition(":")
        if importlib.util.find_spec(module.split(".")[0]) is not None:
            continue
        code = python_defining(cls)
        assert code is not None, f"{use}: no python block of the docs defines class {cls}"
        path = folder.joinpath(*module.split(".")).with_suffix(".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        for package in path.relative_to(folder).parents:
            (folder / package / "__init__.py").touch()
        path.write_text(code.text)


@pytest.mark.parametrize("block", blocks("yaml"), ids=ids(blocks("yaml")))
def test_yaml_block_validates(block: Block, tmp_path: Path, doc_controllers: Path) -> None:
    from tether_agent.registry import choices
    from tether_schemas.loading import parse_scenario

    doc = yaml.safe_load(block.text)
    kind = yaml_kind(doc)
    provide(doc_controllers, doc)
    if kind in ("scenario", "fragment"):
        choices(parse_scenario(doc if kind == "scenario" else merged(doc), block.where))
    elif kind == "campaign":
        from tether_campaign.campaign import load_campaign
        from tether_campaign.grid import cells, check_cells
        from tether_schemas.loading import read_document

        (tmp_path / "campaign.yaml").write_text(block.text)
        (tmp_path / doc["scenario"]).write_text((ROOT / "scenarios" / doc["scenario"])
                                                .read_text())
        campaign, scenario = load_campaign(tmp_path / "campaign.yaml")
        _, problems = check_cells(read_document(scenario), cells(campaign.grid),
                                  campaign.seeds.first, block.where)
        assert not problems
    elif kind == "hosts":
        from tether_deploy.hosts import check_against, load_hosts

        (tmp_path / "hosts.yaml").write_text(block.text)
        ids_ = tuple(a["id"] for a in yaml.safe_load(
            (ROOT / "scenarios" / "uf_formation.yaml").read_text())["agents"])
        check_against(load_hosts(tmp_path / "hosts.yaml"), ids_, block.where)
    else:
        pytest.fail(f"{block.where}: a YAML block that is none of Tether's files")


# -- python and TOML --------------------------------------------------------------------


@pytest.mark.parametrize("block", blocks("python"), ids=ids(blocks("python")))
def test_python_block_compiles_and_runs(block: Block, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    code = compile(block.text, block.where, "exec")
    imported = re.findall(r"^(?:from|import) (\w+)", block.text, re.M)
    if any(importlib.util.find_spec(m) is None for m in imported):
        return  # e.g. dask_jobqueue, for a cluster of the reader's own: compiled only
    if re.search(r"^\S.*\bruns/", block.text, re.M):
        return  # reads a run directory the commands before it make (its own test runs them)
    monkeypatch.chdir(tmp_path)
    exec(code, {"__name__": "doc_block"})


@pytest.mark.parametrize("block", blocks("toml"), ids=ids(blocks("toml")))
def test_toml_block_names_what_exists(block: Block) -> None:
    from tether_agent.registry import load_class
    from tether_plants.registry import load_class as load_plant

    groups = tomllib.loads(block.text)["project"]["entry-points"]
    assert set(groups) <= {"tether.controllers", "tether.dynamics"}, groups
    for target in groups.get("tether.controllers", {}).values():
        load_class(target)
    for target in groups.get("tether.dynamics", {}).values():
        load_plant(target)


# -- shell ------------------------------------------------------------------------------


def _parses(parse: Any, argv: list[str]) -> str:
    """'' if argparse takes ``argv``, else what it said."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parse(argv)
    except SystemExit as exc:
        return "" if exc.code == 0 else err.getvalue().strip().splitlines()[-1]
    return ""


def check_command(words: list[str]) -> list[str]:
    """What is wrong with one pasted command, one sentence each."""
    from tether_cli.main import parse
    from tether_deploy.cli import build_parser

    problems = [f"placeholder {w!r}" for w in placeholders(words)]
    problems += [f"no such file {w}" for w in repo_paths(words) if not (ROOT / w).exists()]
    head, rest = words[0], words[1:]
    if head in ("tether", ".venv/bin/tether"):
        problems += [w for w in [_parses(parse, rest)] if w]
    elif head.endswith("deploy/tether-deploy"):
        problems += [w for w in [_parses(build_parser().parse_args, rest)] if w]
    elif head == "bash" and rest and rest[0] == "deploy/quickstart.sh":
        problems += [w for w in [_parses(parse, ["run", "scenarios/uf_formation.yaml",
                                                 *rest[1:]])] if w]
    elif ((head.endswith("python") or head == "python3") and rest[:1] == ["-m"]
          and importlib.util.find_spec(rest[1].split(".")[0]) is None):
        problems.append(f"no module {rest[1]}")
    return problems


@pytest.mark.parametrize("block", SHELL_BLOCKS, ids=ids(SHELL_BLOCKS))
def test_shell_block_is_pasteable(block: Block) -> None:
    syntax = subprocess.run(["bash", "-n"], input=block.text, text=True, capture_output=True,
                            check=False)
    assert syntax.returncode == 0, syntax.stderr
    problems = [f"`{' '.join(words)}`: {p}" for words in commands(block.text)
                for p in check_command(words)]
    problems += [f"placeholder {m!r}" for m in re.findall(r"<[A-Za-z][\w ]*>", block.text)]
    assert not problems


# -- sessions, run as written ---------------------------------------------------------------


def scratch(tmp_path: Path) -> Path:
    """A folder that sees the repository's folders, as a clone's top would."""
    top = tmp_path / "top"
    top.mkdir()
    for name in ("scenarios", "examples", "docs", "deploy", "bench", "experiments"):
        (top / name).symlink_to(ROOT / name)
    return top


def run_block(block: Block, top: Path, timeout: float, check: bool = True,
              **subst: str) -> str:
    """The block through bash -e in ``top`` (its words ``subst``-ituted), background jobs
    killed at the end; its output (``check``: and it exited 0)."""
    text = block.text
    for old, new in subst.items():
        text = text.replace(old, new)
    script = "set -e\ntrap 'kill $(jobs -p) 2>/dev/null || true' EXIT\n" + text
    done = subprocess.run(["bash", "-c", script], cwd=top, capture_output=True, text=True,
                          timeout=timeout, check=False,
                          env={"PATH": f"{VENV_BIN}:/usr/bin:/bin", "HOME": str(top),
                               "TETHER_TEST_SUITE": os.environ.get("TETHER_TEST_SUITE", "")})
    assert done.returncode == 0 or not check, f"{block.where}:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


def block_starting(path: str, command: str) -> Block:
    found = [b for b in SHELL_BLOCKS if b.path == ROOT / path and b.first_command()
             .startswith(command)]
    assert len(found) == 1, f"{path}: the block that starts with `{command}` moved"
    return found[0]


def masked(text: str) -> list[str]:
    """Lines with their timings masked (the only numbers that differ between runs)."""
    text = re.sub(r"in \d+(\.\d+)? s \(\d+ ticks/s\)", "in # s (# ticks/s)", text)
    return [line.rstrip() for line in text.splitlines() if line.strip()]


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.usefixtures("no_orphans")
def test_the_debugging_session_works_as_written(tmp_path: Path) -> None:
    block = block_starting("docs/debugging.md", "tether router -l tcp/127.0.0.1:7447")
    out = run_block(block, scratch(tmp_path), 240, **{"7447": str(free_port())})
    for said in ("paused at tick 0 of 500", "stepping 5 ticks, then pausing", "rate 0.5",
                 "resumed", "pausing at the next tick", "stop: stopping",
                 "The run was stopped by an operator", "seen enough"):
        assert said in out
    runs = list((tmp_path / "top" / "runs").iterdir())
    metrics = json.loads((runs[0] / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and metrics["stopped_by"] == "operator"
    assert metrics["ticks"] >= 5


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.usefixtures("no_orphans")
@pytest.mark.parametrize(("first", "runs"), [
    ("tether run scenarios/uf_formation.yaml --out runs/uf", 2),
    ("tether run scenarios/unicycle_rendezvous.yaml --inprocess --out runs/rv", 2)])
def test_the_replay_samples_are_what_the_commands_print(tmp_path: Path, first: str,
                                                        runs: int) -> None:
    block = block_starting("docs/debugging.md", first)
    lines = "\n".join(shlex.join(c) for c in commands(block.text))
    # The first `runs` commands: the run, and the replay whose output the docs show.
    session = Block(block.path, block.line, "bash", "\n".join(lines.splitlines()[:runs]))
    # (a replay exits 1 when a command differs, as the second one's do)
    printed = masked(run_block(session, scratch(tmp_path), 240, check=False))
    sample = after(block)
    assert sample is not None and sample.lang == ""
    missing = [line for line in masked(sample.text) if line not in printed]
    assert not missing, "\n".join(printed)


def test_a_placeholder_is_found() -> None:
    """The checker itself: a synopsis in a bash block would be refused."""
    words = next(commands("tether run SCENARIO [--out DIR]  # a synopsis\n"))
    assert check_command(words)
    assert not check_command(next(commands("tether run scenarios/uf_formation.yaml -q")))
    assert check_command(next(commands("tether run scenarios/no_such.yaml")))
    assert check_command(next(commands("tether run scenarios/uf_formation.yaml --fast")))
