"""Reading a recording back with Rerun's own tools: what the tests check.

``ticks_by_entity`` uses the SDK's reader (rerun.chunk.RrdReader, which also
reads files without a footer, e.g. from a killed writer); ``verify`` runs
``rerun rrd verify``, which checks every chunk and the footer.
"""

from __future__ import annotations

import collections
import subprocess
from pathlib import Path


def ticks_by_entity(rrd: Path) -> dict[str, set[int]]:
    """Entity path -> the ticks it has data at (static data is not counted)."""
    from rerun.chunk import RrdReader

    ticks: dict[str, set[int]] = collections.defaultdict(set)
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.is_static or "tick" not in chunk.timeline_names:
            continue
        ticks[chunk.entity_path].update(chunk.to_record_batch().column("tick").to_pylist())
    return dict(ticks)


def static_entities(rrd: Path) -> set[str]:
    """Entity paths with static data (the scene, the styles)."""
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(str(rrd)).stream() if c.is_static}


def recordings(rrd: Path) -> list[tuple[str, str]]:
    """(application id, recording id) of every recording in the file."""
    from rerun.chunk import RrdReader

    return [(r.application_id, r.recording_id) for r in RrdReader(str(rrd)).recordings()
            if r.kind == "recording"]


def verify(rrd: Path, footer: bool = True) -> subprocess.CompletedProcess[str]:
    """``rerun rrd verify FILE`` (exit 0 when valid)."""
    from tether_recorder.viewer import rerun_executable

    argv = [rerun_executable(), "rrd", "verify"]
    if not footer:
        argv += ["--check-footers", "false"]
    return subprocess.run([*argv, str(rrd)], capture_output=True, text=True, timeout=120,
                          check=False)
