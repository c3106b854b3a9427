"""What a campaign survives, checked by what it did: a cell that never succeeds (the
report and its figures), a figure that cannot be drawn, a journal cut mid-line, more
seeds than last time, and a Dask worker killed with SIGKILL in the middle of a run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from proctools import wait_until
from runkit import ROOT
from scenkit import paper
from test_campaign import process_group, table, write_campaign
from tether_cli.main import main as tether

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

# Two cells on one axis: no run reaches a tolerance of 1e-12 in 1 s, and every run is
# within 1e6 of the formation (connected, nothing touched: success); 3 seeds each.
ONE_AXIS = {"task.tolerance": [1e-12, 1e6]}
SEEDS = 3


def campaign(tmp: Path, out: Path) -> subprocess.CompletedProcess[str]:
    """`tether campaign FILE --out OUT --workers 1 -q`, FILE being tmp/campaign.yaml."""
    return subprocess.run([sys.executable, "-m", "tether_cli.main", "campaign",
                           str(tmp / "campaign.yaml"), "--out", str(out), "--workers", "1",
                           "-q"], cwd=ROOT, capture_output=True, text=True, timeout=300)


def resume(tmp: Path, out: Path) -> int:
    """The same campaign again, in this process (no figures: the report is tested above)."""
    return tether(["campaign", str(tmp / "campaign.yaml"), "--out", str(out), "--workers", "1",
                   "-q", "--no-figures"])


def journal(out: Path) -> list[bytes]:
    return (out / "runs.jsonl").read_bytes().splitlines(keepends=True)


def key(line: bytes) -> tuple[int, int]:
    row = json.loads(line)
    return row["cell"], row["seed"]


@pytest.fixture(scope="module")
def one_axis(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """The one-axis campaign run once: (its folder, its out, its stderr)."""
    tmp = tmp_path_factory.mktemp("one_axis")
    write_campaign(tmp, duration=1.0, seeds=SEEDS, grid=ONE_AXIS, name="one-axis")
    out = tmp / "out"
    done = campaign(tmp, out)
    assert done.returncode == 0, done.stderr
    return tmp, out, done.stderr


def copy(one_axis: tuple[Path, Path, str], tmp: Path) -> Path:
    """A copy of the campaign's folder (file, scenario, out) to change; its out."""
    shutil.copytree(one_axis[0], tmp, dirs_exist_ok=True)
    return tmp / "out"


def test_a_cell_that_never_succeeds_gets_its_table_summary_and_figures(
        one_axis: tuple[Path, Path, str]) -> None:
    _, out, stderr = one_axis
    assert "Traceback" not in stderr and "could not draw" not in stderr
    rows = table(out)
    assert [(r["cell"], r["success"]) for r in rows] == [(0, False)] * SEEDS + [(1, True)] * SEEDS
    assert {r["status"] for r in rows} == {"completed"}
    summary = (out / "summary.md").read_text()
    assert f"| 0 | 1e-12 | {SEEDS} | 0/{SEEDS} (0 %) | [0.00, " in summary
    assert f"| 1 | 1000000.0 | {SEEDS} | {SEEDS}/{SEEDS} (100 %) | [0." in summary
    assert "1.00] |" in summary
    for name in ("success_rate", "convergence_time", "fiedler_min"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 0, name


def test_a_figure_that_fails_costs_only_itself_named_on_one_line(
        one_axis: tuple[Path, Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from tether_campaign import report

    out = copy(one_axis, tmp_path)
    shutil.rmtree(out / "figures")
    (out / "summary.md").unlink()

    def broken(*_: Any) -> Any:
        raise ValueError("drawn wrong,\non two lines")

    monkeypatch.setattr(report, "_rate_line", broken)
    assert tether(["campaign", "report", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert f"could not draw {out}/figures/success_rate.png: ValueError: drawn wrong, on two " \
           "lines\n" in err
    assert "Traceback" not in err and "the table and summary.md are complete" in err
    assert (out / "summary.md").exists() and not (out / "figures" / "success_rate.png").exists()
    assert (out / "figures" / "fiedler_min.png").stat().st_size > 0  # the others are drawn


def test_a_journal_cut_mid_line_is_repaired_and_its_run_run_again(
        one_axis: tuple[Path, Path, str], tmp_path: Path) -> None:
    out = copy(one_axis, tmp_path)
    lines = journal(out)
    torn = lines[-1]
    # What kill -9 in the middle of a write leaves: the last line cut, no newline.
    (out / "runs.jsonl").write_bytes(b"".join(lines[:-1]) + torn[: len(torn) // 2])
    assert resume(tmp_path, out) == 0
    after = journal(out)
    assert after[:-1] == lines[:-1]  # every complete line kept as it was
    assert [json.loads(x) for x in after]  # every line whole again
    assert key(after[-1]) == key(torn)  # the torn run, and only it, ran again
    assert sorted(key(x) for x in after) == [(c, s) for c in range(2) for s in range(SEEDS)]
    assert len(table(out)) == 2 * SEEDS


def test_more_seeds_run_only_the_new_seeds(one_axis: tuple[Path, Path, str],
                                           tmp_path: Path) -> None:
    out = copy(one_axis, tmp_path)
    before = journal(out)
    file = tmp_path / "campaign.yaml"
    doc = yaml.safe_load(file.read_text())
    doc["seeds"]["count"] = SEEDS + 1
    file.write_text(yaml.safe_dump(doc))
    assert resume(tmp_path, out) == 0
    after = journal(out)
    assert after[: len(before)] == before  # nothing that had run ran again
    assert sorted(key(x) for x in after[len(before):]) == [(0, SEEDS), (1, SEEDS)]
    assert len(table(out)) == 2 * (SEEDS + 1)


# -- a worker killed mid-run -------------------------------------------------------------


def descendants(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        try:
            parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1]
                                           .split()[1])
        except (ValueError, OSError, IndexError):
            continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def writer_of(pid: int, folder: Path) -> int | None:
    """The process under ``pid`` with a file open in ``folder`` (a run's ticks.log)."""
    for child in descendants(pid):
        try:
            fds = list(Path(f"/proc/{child}/fd").iterdir())
            if any(os.readlink(fd).startswith(f"{folder}/") for fd in fds):
                return child
        except OSError:
            continue
    return None


def kill_a_worker_mid_run(tmp: Path, seeds: int, env: dict[str, str] | None = None,
                          ) -> tuple[Path, tuple[int, int]]:
    """Run the campaign (2 s runs paced at real time, --keep-runs) and SIGKILL the worker
    process of the first run seen writing its run directory; (out, that run's key)."""
    (tmp / "scenario.yaml").write_text(yaml.safe_dump(paper("uf_formation", 2.0,
                                                            realtime=1.0)))
    doc = {"name": "killed", "scenario": "scenario.yaml",
           "seeds": {"first": 0, "count": seeds}, "grid": {"task.gain": [1.0]}}
    (tmp / "campaign.yaml").write_text(yaml.safe_dump(doc))
    out = tmp / "out"
    cmd = [sys.executable, "-m", "tether_cli.main", "campaign", str(tmp / "campaign.yaml"),
           "--out", str(out), "--workers", "1", "--keep-runs", "--no-figures", "-q"]
    victim: list[tuple[int, int]] = []

    def a_run_under_way() -> bool:
        for seed in range(seeds):
            folder = out / "runs" / f"cell0000-seed{seed:06d}"
            worker = writer_of(proc.pid, folder)
            if worker is not None and not (folder / "metrics.json").exists():
                os.kill(worker, signal.SIGKILL)
                victim.append((0, seed))
                return True
        return proc.poll() is not None

    with process_group(cmd, cwd=ROOT, env=os.environ | (env or {})) as proc:
        wait_until(a_run_under_way, 60.0, "a run under way in a worker")
        assert victim, "the campaign ended before a run could be caught"
        assert proc.wait(timeout=90) == 0
    return out, victim[0]


def test_a_worker_killed_mid_run_is_restarted_and_its_run_done(tmp_path: Path) -> None:
    # Dask's nanny restarts the worker and the scheduler runs the task again (README).
    out, killed = kill_a_worker_mid_run(tmp_path, seeds=1)
    (row,) = [json.loads(x) for x in journal(out)]
    assert (row["cell"], row["seed"]) == killed
    assert row["status"] == "completed" and row["metrics"]["ticks"] == 20


def test_a_run_dask_gives_up_on_is_a_lost_row_and_the_next_call_runs_it(
        tmp_path: Path) -> None:
    # allowed-failures 0: the first death of a worker running a task makes Dask give up on
    # it; worker-saturation 1.0: only that task is on the worker (by default a second one
    # waits there, and is given up with it).
    out, killed = kill_a_worker_mid_run(
        tmp_path, seeds=2, env={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
                                "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"})
    rows = {(r["cell"], r["seed"]): r for r in map(json.loads, journal(out))}
    assert sorted(rows) == [(0, 0), (0, 1)]
    assert rows[killed]["status"] == "lost" and "KilledWorker" in rows[killed]["error"]
    (other,) = set(rows) - {killed}
    assert rows[other]["status"] == "completed"  # the campaign went on
    assert {(r["seed"], r["status"]) for r in table(out)} == {(killed[1], "lost"),
                                                             (other[1], "completed")}
    (line,) = [x for x in (out / "summary.md").read_text().splitlines() if x.startswith("| 0 |")]
    assert line.endswith("| 1 |")  # failed to run: 1
    assert resume(tmp_path, out) == 0
    again = [json.loads(x) for x in journal(out)]
    assert len(again) == 3 and (again[-1]["cell"], again[-1]["seed"]) == killed
    assert {r["status"] for r in table(out)} == {"completed"}
