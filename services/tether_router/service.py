"""The router service: a Zenoh session in router mode that logs who comes and goes.

Joins and leaves come from zenoh's transport events rather than from polling
``session.info``: a poll every 0.5 s missed most of a short run's clients
(they connected and left between two polls). Each line names the remote's
kind (client, peer or router), its zid and the address it connected from.
Tether's liveliness tokens (``tether/{run}/alive/{role}/{id}``) are logged
too, so that the log tells which services of which run were reachable here.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO

from tether_bus import keys
from tether_bus.config import ZenohOptions, access_control_on, listen_endpoints, open_session
from tether_bus.security import unauthenticated_warning


def stamp() -> str:
    """UTC with milliseconds, so that the logs of several machines sort together."""
    now = time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(now)) + f".{int(now % 1 * 1000):03d}Z"


class Log:
    """Timestamped lines on one stream, written from the main thread and zenoh's."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self._lock = threading.Lock()

    def __call__(self, text: str) -> None:
        with self._lock:
            self.out.write(f"{stamp()} router: {text}\n")
            self.out.flush()


class Visitors:
    """Who is connected, from transport events; a leave repeats the join's address."""

    def __init__(self, session: Any, log: Log) -> None:
        self.session = session
        self.log = log
        self.address: dict[str, str] = {}

    def on_transport(self, event: Any) -> None:
        import zenoh

        zid, what = str(event.transport.zid), str(event.transport.whatami)
        if event.kind == zenoh.SampleKind.PUT:
            # The link is listed by the time the event arrives (measured); a leave has none.
            links = [str(link.dst) for link in self.session.info.links() if str(link.zid) == zid]
            self.address[zid] = links[0] if links else "?"
            self.log(f"join {what} {zid} from {self.address[zid]}")
        else:
            self.log(f"leave {what} {zid} from {self.address.pop(zid, '?')}")

    def on_token(self, sample: Any) -> None:
        import zenoh

        what = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self.log(f"{what} {sample.key_expr}")


def serve(options: ZenohOptions, *, tokens: bool = True, out: TextIO | None = None,
          stop: threading.Event | None = None) -> int:
    """Route until SIGINT or SIGTERM (or ``stop`` is set); 0 after a clean stop."""
    import zenoh

    # zenoh's own log, when RUST_LOG asks for it: e.g. the access control's decisions,
    # RUST_LOG=zenoh::net::routing::interceptor::access_control=trace (on stdout).
    zenoh.try_init_log_from_env()
    log = Log(out or sys.stdout)
    options = options.with_(mode="router")  # whatever a config file says
    stop = stop or threading.Event()
    with open_session(options) as session:
        visitors = Visitors(session, log)
        listeners = []
        try:  # from here on, SIGINT and SIGTERM end in the same clean stop
            listeners.append(session.info.declare_transport_events_listener(
                visitors.on_transport, history=True))
            if tokens:
                listeners.append(session.liveliness().declare_subscriber(
                    keys.alive_all("*"), visitors.on_token, history=True))
            endpoints = listen_endpoints(options, "router")
            log(f"zid {session.info.zid()} listening on {', '.join(endpoints)}")
            if not access_control_on(options):
                warning = unauthenticated_warning(endpoints, "the router")
                if warning:
                    print(f"tether router: {warning}", file=sys.stderr, flush=True)
            while not stop.wait(0.5):  # wakes for signals: SIGTERM raises SystemExit here
                pass
        except KeyboardInterrupt:
            log("interrupted (SIGINT)")
        except SystemExit:
            log("terminated (SIGTERM)")
        finally:
            for listener in listeners:
                listener.undeclare()
            log(f"stopping; {len(visitors.address)} node(s) still connected")
    return 0
