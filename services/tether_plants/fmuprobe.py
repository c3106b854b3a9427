"""``python -m tether_plants.fmuprobe PATH``: make, initialise and free one instance of an
FMU, in a process of its own (tether_plants.fmu's check: an orchestrator loads no FMU
library). Prints why not and exits 1 if it cannot; exits 0 if it can."""

from __future__ import annotations

import sys

from tether_plants.fmu import probe


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tether_plants.fmuprobe PATH")
        return 2
    failure = probe(argv[0])
    if failure:
        print(failure)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
