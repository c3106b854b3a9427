"""`tether controllers`: the installed controllers (entry-point group tether.controllers),
what they are for, and their parameters as JSON Schema."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tether_agent.registry import installed, load_class


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="one JSON object: name -> target, summary, dynamics, tasks and "
                             "the JSON Schema of its params")


def describe(name: str, target: str) -> dict[str, Any]:
    """One installed controller, or why it does not load."""
    try:
        cls = load_class(name)
    except LookupError as exc:
        return {"target": target, "error": str(exc)}
    doc = (cls.__doc__ or "").strip()
    return {"target": target, "summary": " ".join(doc.split("\n\n")[0].split()),
            "dynamics": list(cls.dynamics), "tasks": list(getattr(cls, "tasks", None) or []),
            "params": cls.Params.model_json_schema()}


def _kind(schema: dict[str, Any]) -> str:
    """A param's JSON Schema type as a reader wants it: the values of an enum, else the
    type (``"paper" | "reverse" | null`` rather than ``string | null``)."""
    if "enum" in schema:
        return " | ".join(json.dumps(v) for v in schema["enum"])
    if "const" in schema:
        return json.dumps(schema["const"])
    return str(schema.get("type", "?"))


def main(args: argparse.Namespace) -> int:
    entries = {name: describe(name, target) for name, target in sorted(installed().items())}
    if args.json:
        print(json.dumps(entries, indent=2))
        return 0
    for name, e in entries.items():
        print(f"{name}  ({e['target']})")
        if "error" in e:
            print(f"    does not load: {e['error']}", file=sys.stderr)
            continue
        print(f"    {e['summary']}")
        tasks = f"; tasks: {', '.join(e['tasks'])}" if e["tasks"] else ""
        print(f"    dynamics: {', '.join(e['dynamics'])}{tasks}")
        for key, prop in e["params"].get("properties", {}).items():
            default = f" = {prop['default']!r}" if "default" in prop else ""
            kind = " | ".join(_kind(x) for x in prop.get("anyOf", [prop]))
            print(f"    params.{key}: {kind}{default}  {prop.get('description', '')}".rstrip())
    return 0
