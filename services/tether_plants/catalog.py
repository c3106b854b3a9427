"""`tether dynamics`: the installed plants (entry-point group tether.dynamics, and the
built-in ones), their state, controls and parameters as JSON Schema."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tether_plants.registry import installed, load_class


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="one JSON object: name -> target, summary, state, control, "
                             "heading, integrated and the JSON Schema of its params")


def describe(name: str, target: str) -> dict[str, Any]:
    """One installed plant, or why it does not load."""
    try:
        cls = load_class(name)
    except LookupError as exc:
        return {"target": target, "error": str(exc)}
    doc = (cls.__doc__ or "").strip()
    return {"target": target, "summary": " ".join(doc.split("\n\n")[0].split()),
            "state": list(cls.state), "control": list(cls.control),
            # an FMU's state and control are its params' (the mapping), not the class's
            "from_params": bool(getattr(cls, "state_from_params", False)),
            "heading": bool(cls.heading), "integrated": cls.integrated(),
            "params": cls.Params.model_json_schema()}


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
        how = "integrated by Tether (euler | rk4)" if e["integrated"] else "steps itself"
        if e["from_params"]:
            print(f"    state and control: from its params (outputs, inputs); {how}")
        else:
            print(f"    state: {', '.join(e['state'])}; control: {', '.join(e['control'])}; "
                  f"{how}")
        for key, prop in e["params"].get("properties", {}).items():
            default = f" = {prop['default']!r}" if "default" in prop else ""
            kind = " | ".join(str(x.get("type", "?")) for x in prop.get("anyOf", [prop]))
            print(f"    params.{key}: {kind}{default}  {prop.get('description', '')}".rstrip())
    return 0
