"""Mosaik's bare lock-step loop, with uf_formation's processes (bench/peers.py).

The scenario runs in the launcher; one "World" simulator (a "Port" entity per agent) and
one "Agent" simulator per agent, each a process that mosaik starts through its command
line. All are time-based with step 1: at step t the world reads the answers to t-1 (the
agent -> world links are time-shifted) and sends every agent its sensor; each agent
answers at t. One round trip per step. Time-shifted links, not weak ones: a same-time
loop through weak links costs mosaik's scheduler about N² (3 steps/s at N = 20, measured).

    python bench/peer_mosaik.py world SIZE CHECKED_FILE HOST:PORT    (mosaik's "cmd")
    python bench/peer_mosaik.py agent SIZE HOST:PORT
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mosaik_api_v3
from mosaik_api_v3.types import CreateResult, InputData, Meta, OutputData, OutputRequest

if TYPE_CHECKING:
    from mosaik.async_scenario import CmdModel


def _meta(model: str) -> Meta:
    """Time-based: no attribute triggers a step, every one is persistent."""
    return {"api_version": "3.0", "type": "time-based",
            "models": {model: {"public": True, "params": [], "attrs": ["sensor", "cmd"]}}}


def _step_of(values: list[Any], who: str, step: int) -> None:
    if len(values) != 1 or values[0] is None or values[0][0] != step:
        raise RuntimeError(f"{who} expected the message of step {step} and got {values}.")


class World(mosaik_api_v3.Simulator):
    def __init__(self, size: int, out: Path) -> None:
        super().__init__(_meta("Port"))  # type: ignore[no-untyped-call]
        self.pad = "x" * max(0, size - 16)  # JSON on the wire: about size bytes a message
        self.ports: list[str] = []
        self.time = 0
        self.out, self.checked = out, 0

    def init(self, sid: str, time_resolution: float = 1.0, **params: Any) -> Meta:
        return self.meta

    def create(self, num: int, model: str, **params: Any) -> list[CreateResult]:
        new = [f"port_{len(self.ports) + i}" for i in range(num)]
        self.ports += new
        return [{"eid": e, "type": model} for e in new]

    def step(self, time: int, inputs: InputData, max_advance: int) -> int:
        self.time = time
        for eid in self.ports if time > 0 else ():  # at 0: the links' initial_data
            _step_of(list(inputs.get(eid, {}).get("cmd", {}).values()), eid, time - 1)
        self.checked += time > 0
        return time + 1

    def finalize(self) -> None:
        # what the launcher checks: mosaik 3.6 ends a run whose simulator failed as if it
        # had finished
        self.out.write_text(str(self.checked))

    def get_data(self, outputs: OutputRequest) -> OutputData:
        return {eid: {"sensor": [self.time, self.pad]} for eid in outputs}


class Agent(mosaik_api_v3.Simulator):
    def __init__(self, size: int) -> None:
        super().__init__(_meta("Agent"))  # type: ignore[no-untyped-call]
        self.pad = "x" * max(0, size - 16)
        self.cmd: list[Any] = []

    def init(self, sid: str, time_resolution: float = 1.0, **params: Any) -> Meta:
        return self.meta

    def create(self, num: int, model: str, **params: Any) -> list[CreateResult]:
        return [{"eid": "agent", "type": model}]

    def step(self, time: int, inputs: InputData, max_advance: int) -> int:
        _step_of(list(inputs.get("agent", {}).get("sensor", {}).values()), "An agent", time)
        self.cmd = [time, self.pad]
        return time + 1

    def get_data(self, outputs: OutputRequest) -> OutputData:
        return {"agent": {"cmd": self.cmd}}


def mosaik_rate(agents: int, steps: int, sensor_bytes: int, command_bytes: int) -> float:
    """Steps per second of the loop (the simulators' start-up not counted)."""
    with tempfile.TemporaryDirectory(prefix="peer-mosaik-") as tmp:
        checked = Path(tmp) / "checked"
        rate = _run(agents, steps, sensor_bytes, command_bytes, checked)
        done = int(checked.read_text()) if checked.exists() else 0
    if done != steps - 1:  # at t the world checks the answers to t - 1
        raise RuntimeError(f"Mosaik's world checked the answers of {done} steps, not "
                           f"{steps - 1}: a simulator failed.")
    return rate


def _run(agents: int, steps: int, sensor_bytes: int, command_bytes: int,
         checked: Path) -> float:
    import mosaik

    from tether_bus.process import PARENT_ENV

    me = Path(__file__).resolve()
    env = {PARENT_ENV: str(os.getpid())}  # each simulator dies with this process

    def cmd(role: str, *args: object) -> CmdModel:
        # posix: mosaik 3.6 splits the command by Windows' rules unless told
        return {"cmd": " ".join(["%(python)s", str(me), role, *map(str, args), "%(addr)s"]),
                "cwd": str(me.parent), "env": env, "posix": True}

    config = {"World": cmd("world", sensor_bytes, checked), "Agent": cmd("agent", command_bytes)}
    world = mosaik.World(config,  # type: ignore[arg-type]
                         mosaik_config={"addr": ("127.0.0.1", 0), "start_timeout": 120},
                         skip_greetings=True, configure_logging=False)
    try:
        ports = world.start("World").Port.create(agents)
        for port in ports:
            agent = world.start("Agent").Agent()
            world.connect(port, agent, "sensor")
            world.connect(agent, port, "cmd", time_shifted=True, initial_data={"cmd": [-1]})
        start = time.perf_counter()
        world.run(until=steps, print_progress=False)  # ends by stopping the simulators
        return steps / (time.perf_counter() - start)
    except BaseException:
        world.shutdown()  # type: ignore[no-untyped-call]
        raise


def main(argv: list[str]) -> int:
    from tether_bus.process import service_setup

    service_setup()  # dies with the launcher; SIGTERM ends it cleanly
    role, size = argv[0], int(argv[1])
    simulator = World(size, Path(argv[2])) if role == "world" else Agent(size)
    sys.argv[1:] = argv[-1:]  # start_simulation reads HOST:PORT from the command line
    mosaik_api_v3.start_simulation(simulator, configure_logging=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
