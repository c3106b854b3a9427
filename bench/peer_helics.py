"""HELICS's bare lock-step loop, with uf_formation's processes (bench/peers.py).

A broker (in the launcher), one "world" federate and N "agent" federates, each in its own
process. Step k: the world, granted time k, publishes one message to each agent and asks
for k+1; each agent, granted k+0.5, reads it, answers and asks for k+1.5; the world,
granted k+1, reads every answer. One round trip per step. The agents ask for k+0.5, not
k: asking for k, an agent is granted k together with the world, before the world has
published (measured: its input was empty). Every federate is uninterruptible, so each
grant is exactly the time asked for, and every answer is checked to carry its step.

    python bench/peer_helics.py world|agent CORE BROKER N_OR_ID STEPS SENSOR_B COMMAND_B OUT
"""

from __future__ import annotations

import struct
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import helics as h

from peers import wait_for
from tether_orchestrator.starters import Children, free_port

# ipc: Boost shared-memory queues named after the broker (one machine only); the others
# are sockets on loopback, on a port of the broker's.
SOCKET_CORES = ("tcp", "zmq", "udp", "tcpss", "zmqss")


def _federate(name: str, core: str, broker: str) -> Any:
    fi = h.helicsCreateFederateInfo()
    h.helicsFederateInfoSetCoreTypeFromString(fi, core)
    h.helicsFederateInfoSetCoreInitString(fi, f"--federates=1 --loglevel=warning {broker}")
    h.helicsFederateInfoSetFlagOption(fi, h.HELICS_FLAG_UNINTERRUPTIBLE, True)
    fed = h.helicsCreateValueFederate(name, fi)
    h.helicsFederateInfoFree(fi)
    return fed


def _close(fed: Any) -> None:
    h.helicsFederateDisconnect(fed)
    h.helicsFederateFree(fed)
    h.helicsCloseLibrary()


def _step_of(data: bytes) -> int:
    return int(struct.unpack_from("<q", data)[0])


def world(core: str, broker: str, n: int, steps: int, size: int, out: Path) -> int:
    fed = _federate("world", core, broker)
    pubs = [h.helicsFederateRegisterGlobalPublication(fed, f"world/to/{i}",
                                                      h.HELICS_DATA_TYPE_RAW, "")
            for i in range(n)]
    subs = [h.helicsFederateRegisterSubscription(fed, f"agent/{i}/cmd", "") for i in range(n)]
    pad = b"\0" * max(0, size - 8)
    h.helicsFederateEnterExecutingMode(fed)
    start = time.perf_counter()
    for k in range(1, steps + 2):
        if h.helicsFederateRequestTime(fed, float(k)) != k:
            raise RuntimeError(f"The world asked for time {k} and was granted another.")
        if k == 2:  # step 1 holds the federates' start-up skew: time steps 2..steps
            start = time.perf_counter()
        for s in subs if k > 1 else ():
            if (got := _step_of(h.helicsInputGetBytes(s))) != k - 1:
                raise RuntimeError(f"At step {k - 1} an agent answered for step {got}.")
        if k <= steps:
            message = struct.pack("<q", k) + pad
            for p in pubs:
                h.helicsPublicationPublishBytes(p, message)
    out.write_text(str((steps - 1) / (time.perf_counter() - start)))
    _close(fed)
    return 0


def agent(core: str, broker: str, i: int, steps: int, size: int) -> int:
    fed = _federate(f"agent{i}", core, broker)
    pub = h.helicsFederateRegisterGlobalPublication(fed, f"agent/{i}/cmd",
                                                    h.HELICS_DATA_TYPE_RAW, "")
    sub = h.helicsFederateRegisterSubscription(fed, f"world/to/{i}", "")
    pad = b"\0" * max(0, size - 8)
    h.helicsFederateEnterExecutingMode(fed)
    for k in range(1, steps + 1):
        if h.helicsFederateRequestTime(fed, k + 0.5) != k + 0.5:
            raise RuntimeError(f"Agent {i} asked for time {k + 0.5} and was granted another.")
        data = h.helicsInputGetBytes(sub)
        if (got := _step_of(data)) != k:
            raise RuntimeError(f"Agent {i} at step {k} read the world's step {got}.")
        h.helicsPublicationPublishBytes(pub, data[:8] + pad)
    _close(fed)
    return 0


def helics_rate(core: str, agents: int, steps: int, sensor_bytes: int,
                command_bytes: int) -> float:
    """Steps per second of the loop on ``core`` (ipc, tcp, zmq, ...), on loopback."""
    name = f"peers{time.monotonic_ns()}"
    init = f"-f {agents + 1} --loglevel=warning"
    where = f"--brokername={name}"
    if core in SOCKET_CORES:
        port = free_port()
        init += f" --local_interface=127.0.0.1 --port={port}"
        where = f"--broker_address=127.0.0.1 --brokerport={port}"
    me = [sys.executable, str(Path(__file__).resolve())]
    common = [core, where, str(steps)]
    broker = h.helicsCreateBroker(core, name, init)
    with tempfile.TemporaryDirectory(prefix="peer-helics-") as tmp:
        children = Children(Path(tmp) / "logs")
        try:
            lead = children.spawn("world", [*me, "world", *common, str(agents),
                                            str(sensor_bytes), str(Path(tmp) / "rate")])
            for i in range(agents):
                children.spawn(f"agent-{i}", [*me, "agent", *common, str(i),
                                              str(command_bytes)])
            wait_for(children, lead, "HELICS")
            return float((Path(tmp) / "rate").read_text())
        finally:
            children.stop_all()
            h.helicsBrokerWaitForDisconnect(broker, 5000)
            h.helicsBrokerDisconnect(broker)
            h.helicsBrokerFree(broker)


def main(argv: list[str]) -> int:
    from tether_bus.process import service_setup

    service_setup()  # dies with the launcher; SIGTERM ends it cleanly
    role, core, where, steps = argv[0], argv[1], argv[2], int(argv[3])
    if role == "world":
        return world(core, where, int(argv[4]), steps, int(argv[5]), Path(argv[6]))
    return agent(core, where, int(argv[4]), steps, int(argv[5]))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
