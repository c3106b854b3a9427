#!/usr/bin/env python3
"""An outside agent: one agent of a Tether run, written with zenoh and msgpack alone.

Start the run first; it prints the run id, the endpoint and this agent's keys:

    tether run scenarios/uf_formation.yaml --external u0 --run demo
    python examples/outside_agent.py --run demo --id u0 -e tcp/127.0.0.1:PORT

The law is consensus for a single integrator: move toward the mean of the
neighbours' relative positions, u = k * mean(neighbor_rel) (zero with no
neighbour in range). Nothing here comes from Tether: the wire is the contract
(docs/agents.md), so the same loop can be written in any language that has a
zenoh binding and msgpack.

The agent answers every reading of tick k with a command stamped k, and exits
0 on the world's run_stop event (1 if the world went away without one). With
--say it also broadcasts a neighbour message with each command, a map {"tick": k,
"from": ID, "heard": [the senders of the messages its reading brought]}, which the
agents within the scenario's network.comm_radius read with their next reading; the
messages it hears are the reading's "messages" map (sender id -> value).
Needs: pip install eclipse-zenoh msgpack
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import msgpack  # type: ignore[import-untyped]  # (msgpack ships no type hints)
import zenoh


def law(neighbor_rel: list[list[float]], gain: float) -> list[float]:
    """u = k * mean(p_j - p_i) over the neighbours in range; [0, 0] with none."""
    n = len(neighbor_rel)
    if n == 0:
        return [0.0, 0.0]
    sx = sum(rel[0] for rel in neighbor_rel)
    sy = sum(rel[1] for rel in neighbor_rel)
    return [gain * (sx / n), gain * (sy / n)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="the run id `tether run` printed")
    parser.add_argument("--id", required=True, help="this agent's id in the scenario")
    parser.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("-m", "--mode", choices=("peer", "client"), default="peer",
                        help="zenoh session mode (default: peer)")
    parser.add_argument("--gain", type=float, default=0.5, help="k of the law (default 0.5)")
    parser.add_argument("--say", action="store_true",
                        help="broadcast a neighbour message with every command")
    parser.add_argument("--log", default=None, metavar="FILE",
                        help="at the end, write one JSON line per reading answered: its "
                             "tick, neighbours, the messages it brought and the answer")
    args = parser.parse_args()

    # The keys of DESIGN.md: every key of the run starts with tether/RUN/.
    prefix = f"tether/{args.run}"
    sensor_key = f"{prefix}/agents/{args.id}/sensor"
    command_key = f"{prefix}/agents/{args.id}/command"
    token_key = f"{prefix}/alive/agent/{args.id}"
    events_key = f"{prefix}/world/events"
    world_token_key = f"{prefix}/alive/world/world"

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
        conf.insert_json5("scouting/multicast/enabled", "false")  # we know where to go

    zenoh.init_log_from_env_or("error")
    stopped = threading.Event()  # the world's run_stop came: the run is over
    world_gone = threading.Event()  # the world's liveliness token went away
    status = ""
    last_tick = -1
    answers: list[dict[str, object]] = []

    print(f"Opening session, connecting to {args.connect or 'zenoh defaults'}...")
    with zenoh.open(conf) as session:
        publisher = session.declare_publisher(command_key)

        def on_sensor(sample: zenoh.Sample) -> None:
            """A reading (a msgpack map, SensorMsg): answer it with the command for its tick."""
            nonlocal last_tick
            try:
                reading = msgpack.unpackb(sample.payload.to_bytes())
                tick = reading["tick"]
            except (ValueError, TypeError, KeyError, msgpack.UnpackException):
                return  # not a reading: ignore it
            if tick <= last_tick:
                return  # a reading we answered already: the world takes one answer per tick
            last_tick = tick
            heard = reading.get("messages", {})  # absent when no message arrived
            try:
                control = law(reading["neighbor_rel"], args.gain)
                answer = {"kind": "command", "tick": tick, "control": control, "phi": 0.0}
                if args.say:
                    answer["message"] = {"tick": tick, "from": args.id, "heard": sorted(heard)}
            except Exception as exc:  # say so: the world applies its miss policy at once
                answer = {"kind": "no_command", "tick": tick, "reason": "controller_error",
                          "error": f"{type(exc).__name__}: {exc}"[:500]}
            publisher.put(msgpack.packb(answer))
            answers.append({"tick": tick, "neighbor_ids": reading.get("neighbor_ids"),
                            "neighbor_rel": reading.get("neighbor_rel"), "messages": heard,
                            "answer": answer})

        def on_event(sample: zenoh.Sample) -> None:
            nonlocal status
            try:
                event = msgpack.unpackb(sample.payload.to_bytes())
            except (ValueError, TypeError, msgpack.UnpackException):
                return
            if isinstance(event, dict) and event.get("kind") == "run_stop":
                status = f"{event.get('status')} at tick {event.get('tick')}"
                stopped.set()

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:  # a crashed world sends no run_stop
                world_gone.set()

        # Subscribers first, the liveliness token last: whoever sees our token (the world,
        # the orchestrator) knows that our sensor subscriber is in place.
        sensor = session.declare_subscriber(sensor_key, on_sensor)
        events = session.declare_subscriber(events_key, on_event)
        world = session.liveliness().declare_subscriber(world_token_key, on_world,
                                                        history=True)
        token = session.liveliness().declare_token(token_key)
        print(f"Agent {args.id} of run {args.run}: declared {token_key}; waiting for readings",
              flush=True)

        while not stopped.wait(0.2):  # (a timeout, so that Ctrl-C is seen)
            if world_gone.is_set():
                stopped.wait(1.0)  # its run_stop may still be on its way
                break
        for declared in (token, world, events, sensor):
            declared.undeclare()  # type: ignore[no-untyped-call]  # (so in zenoh's stubs)
    if args.log:
        with open(args.log, "w", encoding="utf-8") as f:
            f.writelines(json.dumps(a) + "\n" for a in answers)
    if not stopped.is_set():
        print(f"Answered {len(answers)} readings; the world went away without run_stop")
        return 1
    print(f"Answered {len(answers)} readings; the run ended: {status}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
