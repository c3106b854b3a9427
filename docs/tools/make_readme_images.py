"""Regenerate the README's viewer images: docs/images/{viewer,uf-final,uf-error}.png.

    .venv/bin/python docs/tools/make_readme_images.py [--keep DIR]

1. runs the paper's UF formation in process (`tether run --inprocess`; the
   recording.rrd is written from the run's data with the recorder's own code),
2. draws its figures (`tether plot`) and copies two of them,
3. serves the recording with `tether view DIR --web` and screenshots Rerun's web
   viewer in headless Chromium (tests/webshot.py, shared with the tests; needs `chromium`).
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IMAGES = ROOT / "docs" / "images"


def tether(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "tether_cli.main", *args], cwd=ROOT, check=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_http(url: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with urllib.request.urlopen(url, timeout=1.0):
                return
        except OSError:
            time.sleep(0.2)  # polling the server until it answers, with a deadline
    raise SystemExit(f"no answer from {url} within {timeout:g} s")


def screenshot(run: Path, out: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests"))  # webshot lives with the web viewer's test
    from webshot import screenshot as shoot

    web, grpc = free_port(), free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "tether_cli.main", "view", str(run), "--web", "--web-port",
         str(web), "--viewer-port", str(grpc)], cwd=ROOT, stdout=subprocess.DEVNULL)
    try:
        wait_http(f"http://127.0.0.1:{web}/", 60.0)
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Frelay"
        shot = shoot(url, out, timeout=240.0, settle=4.0, size=(1400, 860))
        print(f"{out}: pixel std {shot.std:.3f} after {shot.seconds:.0f} s")
    finally:
        server.terminate()
        server.wait(30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="write the run directory here and keep it (default: a temp dir)")
    args = parser.parse_args()
    IMAGES.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="tether-readme-") as tmp:
        run = args.keep or Path(tmp) / "uf"
        tether("run", "scenarios/uf_formation.yaml", "--inprocess", "--out", str(run),
               "--force", "-q")
        tether("plot", str(run), "--dpi", "110")
        shutil.copy(run / "figures" / "final.png", IMAGES / "uf-final.png")
        shutil.copy(run / "figures" / "error.png", IMAGES / "uf-error.png")
        screenshot(run, IMAGES / "viewer.png")
    for name in ("viewer.png", "uf-final.png", "uf-error.png"):
        print(IMAGES / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
