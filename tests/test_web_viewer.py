"""Rerun's web viewer, served by the recorder (`--viewer web`) and by `tether view --web`,
loads in headless Chromium and paints the run. The screenshot is kept as a test
artefact: test-artifacts/web-viewer.png.

Needs Debian's chromium: skipped with a reason where it is missing, except in CI
(proctools.in_ci), where .ci/run installs it and a missing browser is a failure.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import yaml

from proctools import in_ci, wait_until
from tether_orchestrator.starters import free_port
from webshot import PAINTED_STD, find_chromium, screenshot

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.usefixtures("no_orphans")]
ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "test-artifacts"

if find_chromium() is None and not in_ci():
    pytest.skip("chromium is not installed (apt-get install chromium); CI installs it",
                allow_module_level=True)


def http_ok(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def small(tmp_path: Path) -> Path:
    doc = yaml.safe_load((ROOT / "scenarios" / "uf_formation.yaml").read_text())
    doc["time"]["duration"] = 5.0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def agent_pixels(png: Path) -> int:
    """Pixels of the agents' colour (the recorder's AGENT blue), give or take shading."""
    import matplotlib.image as mpimg

    rgb = (np.asarray(mpimg.imread(png))[..., :3] * 255).astype(int)
    return int((np.abs(rgb - np.array([31, 119, 180])).max(axis=-1) < 25).sum())


def test_live_web_viewer_paints_the_run_in_headless_chromium(tmp_path: Path) -> None:
    grpc, web = free_port(), free_port()
    run = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "run", str(small(tmp_path)), "--out",
         str(tmp_path / "run"), "-q", "--viewer", "web", "--viewer-port", str(grpc),
         "--web-port", str(web), "--linger", "600"],
        cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: http_ok(f"http://127.0.0.1:{web}/") or run.poll() is not None, 60.0,
                   "the web viewer's HTTP server")
        assert run.poll() is None, run.communicate()[1]
        url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
               "%2Frelay")
        shot = screenshot(url, ARTIFACTS / "web-viewer.png", timeout=150.0, settle=2.0)
    finally:
        run.send_signal(signal.SIGINT)  # ends the linger; the recorder closes its file
        _, stderr = run.communicate(timeout=60)
    assert f"Rerun web viewer: {url}" in stderr
    assert shot.std > PAINTED_STD, f"blank page (pixel std {shot.std:.4f}): {shot.console[:5]}"
    assert agent_pixels(ARTIFACTS / "web-viewer.png") > 50, "no agent drawn on the map"


def test_tether_view_web_serves_a_finished_run(tmp_path: Path) -> None:
    from tether_orchestrator.inprocess import run_inprocess
    from tether_recorder.offline import record_run_dir
    from tether_schemas.loading import load_scenario
    from tether_world.rundir import RunDirectory

    out = tmp_path / "run"
    run_inprocess(load_scenario(small(tmp_path)), RunDirectory.create(out))
    record_run_dir(out, say=lambda _: None)
    web = free_port()
    view = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "view", str(out), "--web", "--web-port",
         str(web), "--viewer-port", str(free_port())],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: http_ok(f"http://127.0.0.1:{web}/") or view.poll() is not None,
                   60.0, "tether view --web to serve")
        assert view.poll() is None, view.communicate()
    finally:
        view.terminate()
        stdout, _ = view.communicate(timeout=30)
    assert f"http://127.0.0.1:{web}/?url=" in stdout
    wait_until(lambda: not http_ok(f"http://127.0.0.1:{web}/"), 15.0,
               "the web viewer to stop with tether view")
