"""`tether ctl RUN pause | resume | step [N] | rate FACTOR | status | stop [REASON]`: operate
a distributed run from any machine that reaches it, with zenoh's own flags.

Each command is a query on the world's ``world/ctl`` and the world's reply is its
acknowledgement: `ctl` prints it, and exits 1 when no world of that run answers
within ``--timeout`` (the run does not exist, has ended, or is out of reach).
Pausing, stepping and the rate change when ticks happen, never what they
compute (tether_world.clock).

A session that has just opened does not know its routes yet: through a router, a
peer's query found no queryable about half the time, and zenoh said so at once, not
at the timeout (measured: 14 to 27 of 30 to 50 asks). So `ctl` first waits for the
world's liveliness token (which also tells "no such run" from "a run that does not
answer"), then asks again while the answer is "no queryable" (a query that reached no
queryable was delivered to none, so asking again never runs a command twice), all
within one ``--timeout``.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from typing import Any, Literal

from tether_bus import keys
from tether_bus.codec import decode, pack
from tether_bus.config import ZenohOptions, add_zenoh_arguments, open_session
from tether_core.errors import WireError
from tether_schemas.wire import CtlReply

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
OPS = ("pause", "resume", "step", "rate", "status", "stop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Operate a distributed run: pause its clock, resume it, step N ticks then pause, set "
        "the real-time rate (0: as fast as possible), print its status, or stop it. The run's "
        "world acknowledges every command. Reach it with zenoh's flags, e.g. -e "
        "tcp/HOST:PORT (the endpoint `tether run` prints), or through a router.")
    parser.add_argument("run", metavar="RUN", help="the run id (tether run --run RUN sets it; "
                                                   "events.jsonl's run_start names it)")
    parser.add_argument("op", choices=OPS, help="what to do")
    parser.add_argument("arg", nargs="?", default=None,
                        help="step: N ticks (default 1); rate: FACTOR (>= 0); stop: REASON")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for the world's answer (default 5)")
    add_zenoh_arguments(parser)


def request(op: str, arg: str | None) -> dict[str, Any]:
    """The CtlMsg of a command line; ValueError naming what is wrong."""
    msg: dict[str, Any] = {"kind": "ctl", "op": op}
    if op == "step":
        n = 1 if arg is None else _int(arg)
        if n < 1:
            raise ValueError(f"step N: expected a whole number >= 1, got {arg}")
        msg["n"] = n
    elif op == "rate":
        if arg is None:
            raise ValueError("rate FACTOR: give the real-time factor, e.g. 1 (0: as fast as "
                             "possible)")
        factor = _float(arg)
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"rate FACTOR: expected a number >= 0, got {arg}")
        msg["factor"] = factor
    elif op == "stop":
        msg["reason"] = arg or ""
    elif arg is not None:
        raise ValueError(f"{op} takes no argument, got {arg!r}")
    return msg


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"step N: expected a whole number, got {text!r}") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"rate FACTOR: expected a number, got {text!r}") from None


# Why no reply came: no world of the run was seen, or one was seen and did not answer.
Unanswered = Literal["unseen", "silent"]
RETRY_S = 0.02  # between two asks that found no queryable yet


def ask(options: ZenohOptions, run: str, msg: dict[str, Any],
        timeout: float) -> CtlReply | Unanswered:
    """The world's reply to one command within ``timeout`` seconds, or why there was none
    (WireError for a refusal)."""
    deadline = time.monotonic() + timeout
    with open_session(options) as session:
        if not _world_seen(session, run, deadline):
            return "unseen"
        retry = threading.Event()  # never set: its wait is the pause between two asks
        while (remaining := deadline - time.monotonic()) > 0:
            errors = []
            for reply in session.get(keys.ctl(run), payload=pack(msg), timeout=remaining):
                if reply.ok is not None:
                    return decode(reply.ok.payload.to_bytes(), CtlReply)
                errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
            if errors == ["Timeout"]:  # zenoh's own: the world got it and did not answer
                return "silent"
            if errors:
                raise WireError("; ".join(errors))
            retry.wait(min(RETRY_S, max(remaining, 0.0)))  # not routed yet: ask again
    return "silent"


def _world_seen(session: Any, run: str, deadline: float) -> bool:
    """Whether the world's liveliness token of ``run`` is seen before ``deadline``."""
    import zenoh

    seen = threading.Event()

    def on_token(sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    with session.liveliness().declare_subscriber(keys.alive(run, "world", "world"), on_token,
                                                 history=True):
        return seen.wait(max(deadline - time.monotonic(), 0.0))


def describe(reply: CtlReply) -> list[str]:
    alive = ", ".join(reply.alive[:20]) + (" ..." if len(reply.alive) > 20 else "")
    return [f"run {reply.run_id}: {reply.state} at tick {reply.tick} of {reply.ticks} "
            f"(t = {reply.t:g} s), rate {reply.rate:g}"
            + (" (as fast as possible)" if reply.rate == 0 else ""),
            f"agents alive: {len(reply.alive)}" + (f" ({alive})" if alive else "")]


def main(args: argparse.Namespace) -> int:
    try:
        msg = request(args.op, args.arg)
    except ValueError as exc:
        print(f"tether ctl: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.timeout > 0:
        print(f"tether ctl: --timeout: expected a number > 0, got {args.timeout}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        reply = ask(ZenohOptions.from_args(args), args.run, msg, args.timeout)
    except WireError as exc:
        print(f"tether ctl: the world of run {args.run} refused {args.op}: {exc}",
              file=sys.stderr)
        return EXIT_FAILED
    if reply == "unseen":
        print(f"tether ctl: no world of run {args.run} was seen within {args.timeout:g} s: no "
              "such run, or it has ended, or it is out of reach with these zenoh flags "
              "(-m/-e/-c; `tether run` prints the endpoint of each run)", file=sys.stderr)
        return EXIT_FAILED
    if reply == "silent":
        print(f"tether ctl: the world of run {args.run} was seen but did not answer {args.op} "
              f"within {args.timeout:g} s", file=sys.stderr)
        return EXIT_FAILED
    if reply.message:
        print(f"{args.op}: {reply.message}")
    for line in describe(reply):
        print(line)
    return EXIT_OK if reply.ok else EXIT_FAILED
