"""`tether run` as a user meets it: progress on a terminal, nothing on a pipe, bad input."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from runkit import assert_made_as_asked
from scenkit import paper

RUN = [sys.executable, "-m", "tether_cli.main", "run"]


def short(tmp_path: Path) -> Path:
    doc = paper("unicycle_rendezvous", 10.0)
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def on_a_terminal(argv: list[str], cwd: Path) -> tuple[int, str]:
    """Run with stdout and stderr on a pseudo-terminal; return the exit code and the screen."""
    primary, secondary = pty.openpty()
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=secondary, stderr=secondary,
                            cwd=cwd, env=os.environ | {"COLUMNS": "100"})
    os.close(secondary)
    chunks = []
    while True:
        try:
            data = os.read(primary, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(primary)
    return proc.wait(timeout=120), b"".join(chunks).decode(errors="replace")


@pytest.mark.parametrize("mode", [["--inprocess"], []], ids=["inprocess", "distributed"])
def test_progress_on_a_terminal_and_a_summary(tmp_path: Path, mode: list[str]) -> None:
    path = short(tmp_path)
    code, screen = on_a_terminal([*RUN, str(path), "--out", "out", *mode], tmp_path)
    assert code == 0, screen
    assert "tick " in screen and "/100" in screen
    assert "converged" in screen and "Run directory" in screen
    assert_made_as_asked(tmp_path / "out", yaml.safe_load(path.read_text()), *mode)


def test_no_progress_on_a_pipe_and_a_default_run_directory(tmp_path: Path) -> None:
    result = subprocess.run([*RUN, str(short(tmp_path)), "--inprocess"], capture_output=True,
                            text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "/100" not in result.stderr
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("unicycle_rendezvous-")
    assert (runs[0] / "trajectory.npz").exists()


@pytest.mark.parametrize("content", ["name: [unclosed", "\x00\x01binary", "name: x\n"])
def test_bad_input_exits_2_and_starts_nothing(tmp_path: Path, content: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    result = subprocess.run([*RUN, str(path), "--out", "out"], capture_output=True, text=True,
                            cwd=tmp_path, timeout=60)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "bad.yaml" in result.stderr
    assert not (tmp_path / "out").exists()
