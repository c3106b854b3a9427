"""`tether router`: run a Zenoh router that the services of a multi-machine run connect to.

    tether router -l tcp/0.0.0.0:7447        # then: every service with -m client -e tcp/HOST:7447

It logs, one timestamped line each on stdout, every node that connects or
leaves (client, peer or router, with its zid and address) and every Tether
liveliness token, and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import re
import sys

from tether_bus.config import ZenohOptions

DEFAULT_LISTEN = "tcp/[::]:7447"  # zenoh's own default for routers: every interface
EXIT_FAILED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument("-l", "--listen", metavar="ENDPOINT", action="append", default=None,
                       help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN}, "
                            "e.g. tcp/0.0.0.0:7447 or tcp/10.0.0.1:7447)")
    group.add_argument("-e", "--connect", metavar="ENDPOINT", action="append", default=None,
                       help="another router to connect to, for a mesh of routers (repeatable)")
    group.add_argument("-c", "--config", metavar="FILE", default=None,
                       help="zenoh JSON5 configuration file (TLS, access control...); the "
                            "flags above override it, and the mode is always router")
    parser.add_argument("--no-tokens", action="store_true",
                        help="do not log Tether liveliness tokens, only connections")


def options_from(args: argparse.Namespace) -> ZenohOptions:
    listen = args.listen or ([] if args.config else [DEFAULT_LISTEN])
    return ZenohOptions(mode="router", connect=tuple(args.connect or ()), listen=tuple(listen),
                        config=args.config)


def main(args: argparse.Namespace) -> int:
    """0 after a clean stop (SIGINT/SIGTERM); 1 if the router cannot start; 130 if
    interrupted while it was still opening its session."""
    from tether_bus.process import service_setup
    from tether_router.service import serve

    service_setup()
    try:
        return serve(options_from(args), tokens=not args.no_tokens)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # zenoh.ZError: a port in use, a bad endpoint or config file
        if type(exc).__name__ != "ZError":
            raise
        # zenoh appends the Rust source location of each cause; the user needs only the cause.
        text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc))
        print(f"tether router: cannot start: {text}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":  # `python -m tether_router.cli`, until `tether router` is wired
    parser = argparse.ArgumentParser(prog="tether router", description=__doc__.split("\n")[0])
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
