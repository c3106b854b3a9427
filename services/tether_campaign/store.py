"""A campaign's directory: what it is (campaign.json), the journal of finished runs
(runs.jsonl), and the table (results.parquet).

The journal is the record: one JSON line per finished run, appended and flushed
as the run finishes, so a campaign killed at any moment (kill -9 included) keeps
every run it finished; a line cut short by the kill is dropped when the journal
is read again. JSON keeps every float bit for bit (Python writes the shortest
repr that reads back to the same double). results.parquet is made from the
journal, sorted by cell and seed, and replaced atomically (written to a
temporary name, renamed) every few seconds and at the end; ``tether campaign
report DIR`` reads only the table and campaign.json.

A run is done when the journal holds a row for its (cell, seed) whose status is
not ``lost`` (Dask could not complete it); the last row for a run wins, so the
table has one row per run.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import IO, Any

from tether_core.errors import RunDirectoryError

MANIFEST, JOURNAL, TABLE = "campaign.json", "runs.jsonl", "results.parquet"
TABLE_EVERY_S = 5.0
FIRST_COLUMNS = ("cell", "seed")
LAST_COLUMNS = ("success", "status", "error")


class Store:
    def __init__(self, path: Path, manifest: dict[str, Any]) -> None:
        self.path = path
        self.manifest = manifest
        self.rows: dict[tuple[int, int], dict[str, Any]] = {}
        self._journal: IO[str] | None = None
        self._written = 0.0

    @classmethod
    def open(cls, path: Path, manifest: dict[str, Any]) -> Store:
        """Create ``path`` for this campaign, or reopen it if it holds the same campaign
        (RunDirectoryError if it holds another one)."""
        if path.exists() and not path.is_dir():
            raise RunDirectoryError(f"--out {path} exists and is not a directory")
        old = path / MANIFEST
        if old.exists():
            theirs = json.loads(old.read_text(encoding="utf-8"))
            if theirs.get("fingerprint") != manifest["fingerprint"]:
                raise RunDirectoryError(
                    f"--out {path} holds another campaign ({theirs.get('name')!r}, a different "
                    "scenario, mode or grid); choose another folder")
        elif path.exists() and any(path.iterdir()):
            raise RunDirectoryError(f"--out {path} is not empty and holds no campaign; choose "
                                "another folder")
        path.mkdir(parents=True, exist_ok=True)
        _atomic_write(path / MANIFEST, json.dumps(manifest, indent=2).encode() + b"\n")
        store = cls(path, manifest)
        store._load()
        store._journal = (path / JOURNAL).open("a", encoding="utf-8")
        return store

    def _load(self) -> None:
        journal = self.path / JOURNAL
        if not journal.exists():
            return
        data = journal.read_bytes()
        if data and not data.endswith(b"\n"):  # the last line was cut by a kill: drop it
            cut = data.rfind(b"\n") + 1
            with journal.open("r+b") as f:
                f.truncate(cut)
            data = data[:cut]
        for line in data.splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            self.rows[(row["cell"], row["seed"])] = row

    def done(self, cell: int, seed: int) -> bool:
        row = self.rows.get((cell, seed))
        return row is not None and row["status"] != "lost"

    def add(self, row: dict[str, Any]) -> None:
        assert self._journal is not None
        self.rows[(row["cell"], row["seed"])] = row
        self._journal.write(json.dumps(row, allow_nan=True) + "\n")
        self._journal.flush()  # in the OS's hands: survives kill -9 of this process
        if time.monotonic() - self._written > TABLE_EVERY_S:
            self.write_table()

    def write_table(self, keys: set[tuple[int, int]] | None = None) -> Path:
        """results.parquet from the rows (only ``keys`` if given), sorted by cell, seed."""
        if self._journal is not None:
            self._journal.flush()
            os.fsync(self._journal.fileno())
        rows = [self.rows[k] for k in sorted(self.rows) if keys is None or k in keys]
        table = to_table(rows, self.manifest)
        import pyarrow.parquet as pq  # type: ignore[import-untyped]

        tmp = self.path / f".{TABLE}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.path / TABLE)
        self._written = time.monotonic()
        return self.path / TABLE

    def close(self) -> None:
        if self._journal is not None:
            self._journal.close()
            self._journal = None


def flatten(row: dict[str, Any], manifest: dict[str, Any]) -> dict[str, Any]:
    """A journal row as a table row: cell, seed, one column per grid path, the metrics'
    scalars, success, status, error."""
    cell = manifest["cells"][row["cell"]]
    out: dict[str, Any] = {"cell": row["cell"], "seed": row["seed"]}
    out.update(cell)
    out.update(row["metrics"])
    out.update(success=row["success"], status=row["status"], error=row["error"])
    return out


def to_table(rows: list[dict[str, Any]], manifest: dict[str, Any]) -> Any:
    import pyarrow as pa

    flat = [flatten(r, manifest) for r in rows]
    paths = list(manifest["grid"])
    metric_keys = sorted({k for r in rows for k in r["metrics"]} - set(paths))
    names = [*FIRST_COLUMNS, *paths, *metric_keys, *LAST_COLUMNS]
    columns = {}
    for name in names:
        values = [r.get(name) for r in flat]
        columns[name] = _column(values)
    return pa.table(columns)


def _column(values: list[Any]) -> Any:
    import pyarrow as pa

    if all(v is None for v in values):
        return pa.array(values, type=pa.null())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values if v is not None):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values
           if v is not None):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: one JSON text each
        return pa.array([None if v is None else json.dumps(v) for v in values],
                        type=pa.string())


def read_table(path: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """results.parquet as rows, and campaign.json."""
    import pyarrow.parquet as pq

    if not (path / TABLE).exists():
        raise RunDirectoryError(f"{path}: no {TABLE} (not a campaign directory, or no run "
                            "finished yet)")
    manifest = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    return pq.read_table(path / TABLE).to_pylist(), manifest


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
