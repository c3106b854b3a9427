"""The fenced code blocks of README.md and docs/*.md, and how to check them (tests/test_docs.py:
every command and YAML block works when pasted).

A ```bash block holds commands to paste: no placeholders (a synopsis such as `tether run
SCENARIO [--out DIR]` goes in a ```text block). A ```yaml block is a scenario, a campaign,
a deploy hosts file, or a fragment of a scenario that a user pastes into one (merged into
the paper's scenario that fits it). Blocks without a language are sample output.
"""

from __future__ import annotations

import copy
import re
import shlex
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGUAGES = {"bash", "sh", "yaml", "python", "toml", "text", ""}
FENCE = re.compile(r"^( *)```(\w*)\n(.*?)^\1```", re.S | re.M)
# Folders of the repository: a path under one of them must exist (no command makes them).
REPO_DIRS = ("scenarios/", "examples/", "deploy/", "bench/", "docs/", "experiments/", "tests/")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int
    lang: str
    text: str

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"

    def first_command(self) -> str:
        return next((" ".join(c) for c in commands(self.text)), "")


def blocks(*langs: str) -> list[Block]:
    """Every fenced block of the docs (of these languages, if given), dedented."""
    out = []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            indent = len(m.group(1))
            body = "".join(line[indent:] if line[:indent].isspace() else line
                           for line in m.group(3).splitlines(keepends=True))
            block = Block(path, text.count("\n", 0, m.start()) + 1, m.group(2), body)
            if not langs or block.lang in langs:
                out.append(block)
    return out


def after(block: Block) -> Block | None:
    """The next block of the same file, if any."""
    same = [b for b in blocks() if b.path == block.path and b.line > block.line]
    return same[0] if same else None


# -- shell ------------------------------------------------------------------------------

CONTROL = {"&&", "||", ";", "|", "&", ";;", "(", ")"}
KEYWORDS = {"do", "then", "else", "{", "}", "!"}
WRAPPERS = {"nice": 2, "exec": 0, "sudo": 0, "time": 0, "timeout": 1}


def commands(text: str) -> Iterator[list[str]]:
    """The words of each simple command of a shell block (continuations joined, comments,
    heredoc bodies and loop headers left out; `nice -n 10`, `ip netns exec NS` and
    leading VAR=value assignments stripped)."""
    lines = text.replace("\\\n", " ").splitlines()
    heredoc: str | None = None
    for line in lines:
        if heredoc is not None:
            heredoc = None if line.strip() == heredoc else heredoc
            continue
        marker = re.search(r"<<-?\s*'?(\w+)'?", line)
        if marker:
            heredoc = marker.group(1)
            line = line[: marker.start()]
        lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        lexer.commenters = "#"
        words: list[str] = []
        for token in [*lexer, ";"]:
            if token not in CONTROL and not set(token) <= set("&|;<>"):
                words.append(token)
                continue
            command = _bare(words)
            if command and command[0] not in ("for", "while", "if", "done", "fi", "case",
                                              "esac"):
                yield command
            words = []


def _bare(words: list[str]) -> list[str]:
    words = list(words)
    while words and (words[0] in KEYWORDS or re.match(r"^\w+=", words[0])):
        words.pop(0)
    while words and words[0] in WRAPPERS:
        skip = WRAPPERS[words.pop(0)]
        if words and words[0].startswith("-"):
            words = words[skip:]
    if words[:3] == ["ip", "netns", "exec"]:
        words = words[4:]
    return words


PLACEHOLDER = re.compile(r"(^|/)[A-Z][A-Z_]{1,}(\.\w+)?(/|$)|^\[|^<.*>$")


def placeholders(words: list[str]) -> list[str]:
    """Words that stand for something to fill in (SCENARIO, DIR, [--out DIR], <url>)."""
    return [w for w in words if "$" not in w and PLACEHOLDER.search(w)]


def repo_paths(words: list[str]) -> list[str]:
    """Words that name files of the repository (which must exist)."""
    return [w for w in words if w.startswith(REPO_DIRS) and "$" not in w and "*" not in w]


# -- YAML -------------------------------------------------------------------------------


def yaml_kind(doc: Any) -> str:
    """scenario, campaign, hosts (tether-deploy), or fragment (of a scenario)."""
    if not isinstance(doc, dict):
        return "other"
    if "hosts" in doc:
        return "hosts"
    if "scenario" in doc and ("grid" in doc or "seeds" in doc):
        return "campaign"
    if "name" in doc and "agents" in doc:
        return "scenario"
    return "fragment"


def paper_doc(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    return doc


def merged(fragment: dict[str, Any]) -> dict[str, Any]:
    """A fragment pasted into the paper's scenario it is written for: the rendezvous if it
    names a rendezvous task or the rendezvous' robots (r0, r1...), else the UF formation.
    Sections merge key by key; a task of another kind replaces the task; agents update
    the base's agents of the same id, and a team of new ids replaces the base's team."""
    text = yaml.safe_dump(fragment)
    rendezvous = "kind: rendezvous" in text or re.search(r"\br[0-9]\b", text) is not None
    base = paper_doc("unicycle_rendezvous" if rendezvous else "uf_formation")
    out = copy.deepcopy(base)
    for key, value in fragment.items():
        if key == "task" and value.get("kind", base["task"]["kind"]) != base["task"]["kind"]:
            out["task"] = value
        elif key == "agents":
            out["agents"] = _merged_agents(base["agents"], value)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep(out[key], value)
        else:
            out[key] = value
    return out


def _merged_agents(base: list[dict[str, Any]], given: list[dict[str, Any]]) -> list[Any]:
    known = {a["id"]: k for k, a in enumerate(base)}
    if not any(a.get("id") in known for a in given):
        return given
    out = copy.deepcopy(base)
    for agent in given:
        if agent.get("id") in known:
            out[known[agent["id"]]].update(agent)
        else:
            out.append(agent)
    return out


def _deep(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for key, value in b.items():
        out[key] = (_deep(out[key], value) if isinstance(value, dict)
                    and isinstance(out.get(key), dict) else value)
    return out


def import_paths(doc: Any) -> set[str]:
    """The ``use: package.module:Class`` of a document, wherever they are."""
    text = yaml.safe_dump(doc)
    return set(re.findall(r"use: ([\w.]+:\w+)", text))


def python_defining(cls: str) -> Block | None:
    """The first python block of the docs that defines ``class cls``."""
    return next((b for b in blocks("python") if re.search(rf"^class {cls}\b", b.text, re.M)),
                None)


def write_controller_blocks(folder: Path) -> list[Path]:
    """Every python block of the docs that defines a tether.Controller, as a module of
    ``folder`` (for tests/typecheck_users.sh: what users copy must type-check)."""
    out = []
    for k, block in enumerate(blocks("python")):
        if re.search(r"^class \w+\(tether\.Controller", block.text, re.M):
            path = folder / f"doc_{block.path.stem.lower()}_{k}.py"
            path.write_text(block.text)
            out.append(path)
    return out


if __name__ == "__main__":  # python tests/dockit.py FOLDER: write the controller blocks
    import sys

    for written in write_controller_blocks(Path(sys.argv[1])):
        print(written)
