"""A screenshot of a web page (Rerun's web viewer) with headless Chromium, no extra packages.

Chromium's ``--screenshot`` flag fires before the viewer's WebAssembly has
loaded, so this drives Chromium over the DevTools protocol on a pipe
(``--remote-debugging-pipe``: JSON messages separated by NUL bytes on fds 3
and 4) and polls screenshots until the page paints something that is not a
blank or loading screen, with a deadline. Used by the tests and by
docs/tools/make_readme_images.py.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--remote-debugging-pipe",
)
# Software GL, should plain --disable-gpu give the page no WebGL at all.
SOFTWARE_GL = ("--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader")
# A blank or "loading" page has a pixel standard deviation below ~0.01 (0..1 scale);
# the viewer with data is above 0.1.
PAINTED_STD = 0.05
# Done when painted and the mean pixel change between polls stays below this for `settle` s.
STILL_DIFF = 0.002
POLL_S = 1.0


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _rgb(png: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    return np.asarray(mpimg.imread(io.BytesIO(png), format="png"))[..., :3]


def pixel_std(png: bytes) -> float:
    """Standard deviation of a PNG's RGB values on a 0..1 scale."""
    return float(_rgb(png).std())


@dataclass
class Shot:
    png: bytes
    std: float
    seconds: float
    console: list[str] = field(default_factory=list)  # console errors and exceptions


class _Pipe:
    """The DevTools protocol over Chromium's pipe."""

    def __init__(self, write_fd: int, read_fd: int) -> None:
        self.w, self.r = write_fd, read_fd
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, params: dict[str, Any] | None = None,
             session: str | None = None, timeout: float = 30.0) -> dict[str, Any]:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            reply = self._read(end - time.monotonic())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return dict(reply.get("result", {}))
            self.events.append(reply)

    def _read(self, timeout: float) -> dict[str, Any]:
        while b"\0" not in self.buf:
            ready, _, _ = select.select([self.r], [], [], max(0.0, timeout))
            if not ready:
                raise TimeoutError("Chromium did not answer in time")
            chunk = os.read(self.r, 1 << 20)
            if not chunk:
                raise EOFError("Chromium closed its DevTools pipe (it exited)")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\0", 1)
        return dict(json.loads(line))


def screenshot(url: str, out: Path, *, timeout: float = 90.0, size: tuple[int, int] = (1280, 800),
               software_gl: bool = False, chromium: str | None = None,
               settle: float = 3.0) -> Shot:
    """Load ``url`` and save a PNG to ``out`` once the page is painted and has stopped
    changing for ``settle`` seconds (data streams in after the UI appears), or at the
    deadline, whatever it shows then.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (apt-get install chromium)")
    profile = tempfile.mkdtemp(prefix="tether-chromium-")
    to_chrome_r, to_chrome_w = os.pipe()
    from_chrome_r, from_chrome_w = os.pipe()

    def child_fds() -> None:  # Chromium expects its pipe on fds 3 (in) and 4 (out)
        a, b = os.dup(to_chrome_r), os.dup(from_chrome_w)
        os.dup2(a, 3)
        os.dup2(b, 4)

    argv = [exe, *CHROMIUM_FLAGS, *(SOFTWARE_GL if software_gl else ()),
            f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}", "about:blank"]
    log = Path(profile) / "chromium.log"
    with log.open("wb") as err:
        process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=err, preexec_fn=child_fds, close_fds=False)
    os.close(to_chrome_r)
    os.close(from_chrome_w)
    started = time.monotonic()
    try:
        cdp = _Pipe(to_chrome_w, from_chrome_r)
        target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            cdp.call(f"{domain}.enable", session=session)
        cdp.call("Emulation.setDeviceMetricsOverride", {
            "width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False},
            session=session)
        cdp.call("Page.navigate", {"url": url}, session=session)
        shot, previous, still = b"", None, 0.0
        end = started + timeout
        while time.monotonic() < end:
            try:
                data = cdp.call("Page.captureScreenshot", {"format": "png"}, session=session)
            except RuntimeError as exc:  # the navigation has not committed yet
                if "Not attached" not in str(exc):
                    raise
                time.sleep(0.2)
                continue
            shot = base64.b64decode(data["data"])
            pixels = _rgb(shot)
            painted = float(pixels.std()) > PAINTED_STD
            if painted and previous is not None and \
                    float(np.abs(pixels - previous).mean()) < STILL_DIFF:
                still += POLL_S
            else:
                still = 0.0
            if still >= settle:
                break
            previous = pixels
            time.sleep(POLL_S)  # polling the page until it is painted and still, with a deadline
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(shot)
        result = Shot(shot, pixel_std(shot), time.monotonic() - started, _errors(cdp.events))
        # Browser.close lets Chromium reap its own helper processes; a SIGTERM would leave
        # them to init (zombies where init does not reap).
        with contextlib.suppress(OSError, EOFError, TimeoutError, RuntimeError):
            cdp.call("Browser.close", timeout=10.0)
        return result
    finally:
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        os.close(to_chrome_w)
        os.close(from_chrome_r)
        shutil.rmtree(profile, ignore_errors=True)


def _errors(events: list[dict[str, Any]]) -> list[str]:
    """Console errors and uncaught exceptions the page reported."""
    out = []
    for e in events:
        params = e.get("params", {})
        if e.get("method") == "Runtime.exceptionThrown":
            out.append(str(params.get("exceptionDetails", {}).get("text", "exception")))
        elif e.get("method") == "Runtime.consoleAPICalled" and params.get("type") == "error":
            out.append(" ".join(str(a.get("value", a.get("description", "")))
                                for a in params.get("args", []))[:300])
        elif e.get("method") == "Log.entryAdded" and \
                params.get("entry", {}).get("level") == "error":
            out.append(str(params["entry"].get("text", ""))[:300])
    return out
