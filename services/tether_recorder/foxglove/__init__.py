"""Foxglove, through Foxglove's own SDK (``foxglove-sdk``, imported as ``foxglove``): the run
as Foxglove's 3D, Plot and Log panels show it, one set of topics for every way of getting it.

- :mod:`.messages`: the SDK messages of a run (scene, poses, metrics, events), built from
  the StateMsgs and EventMsgs the recorder logs;
- :mod:`.publisher`: those messages on the SDK channels of one Context (the topics);
- :mod:`.live`: a WebSocket server in the recorder (``tether run --viewer foxglove``) on the
  run's simulated time, with the static scene and the current state for late viewers;
- :mod:`.playback`: a finished run served with play, pause and seek
  (``tether view DIR --foxglove``).

``tether export --format mcap`` (tether_export.to_mcap) writes the same topics with the
SDK's ``open_mcap``. The SDK is the extra ``foxglove``; without it, :func:`require_sdk`
says how to install it.
"""

from __future__ import annotations

import importlib.util
import urllib.parse

from tether_core.errors import ViewerUnavailable

SDK_MISSING = ("the Foxglove SDK is not installed: install Tether's extra `foxglove` "
               "(pip install 'tether-cosim[foxglove]', or in a checkout "
               "`bash deploy/install.sh foxglove`)")


def sdk_available() -> bool:
    """Whether ``import foxglove`` would find the SDK (without importing it)."""
    try:
        return importlib.util.find_spec("foxglove") is not None
    except (ImportError, ValueError):
        return False


def require_sdk() -> None:
    """ViewerUnavailable naming the extra to install, if the SDK is missing."""
    if not sdk_available():
        raise ViewerUnavailable(SDK_MISSING)


def app_link(url: str) -> str:
    """The Foxglove web app, opened on a WebSocket URL."""
    return ("https://app.foxglove.dev/?ds=foxglove-websocket&ds.url="
            + urllib.parse.quote(url, safe=""))


def announce(url: str) -> str:
    """How to open a live server in the Foxglove app: one line."""
    return (f"Foxglove: open {url} in the Foxglove app (Open connection > Foxglove WebSocket), "
            f"or in a browser: {app_link(url)}")
