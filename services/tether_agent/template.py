"""`tether new-controller NAME [--dir DIR]`: a new controller package, ready to install.

It writes DIR/NAME/ with a pyproject.toml that registers the controller as NAME in the
entry-point group ``tether.controllers``, a module ``PKG/law.py`` (PKG is NAME with
'-' as '_') holding a ``tether.Controller`` subclass with ``Params`` and ``step``, a
scenario that runs it, a unit test, and a README with the commands to install,
validate and run it. The scenario names the class by import path (``use:
PKG.law:Class``), which works installed or not (with DIR/NAME on PYTHONPATH); once
installed, ``use: NAME`` works too. docs/controllers.md has the whole story.
"""

from __future__ import annotations

import argparse
import importlib.util
import keyword
import re
import sys
from pathlib import Path
from string import Template

from tether_agent.registry import installed

EXIT_OK, EXIT_BAD_INPUT = 0, 2
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Write a new controller package, ready to install: DIR/NAME/ with pyproject.toml "
        "(the entry point NAME in group tether.controllers), PKG/law.py (a tether.Controller "
        "with Params and step; PKG is NAME with '-' as '_'), scenario.yaml, tests/ and a "
        "README with the commands to install, validate and run it.")
    parser.epilog = ("exit codes: 0 written, 2 bad NAME or DIR/NAME exists and is not empty "
                     "(nothing is written)")
    parser.add_argument("name", metavar="NAME",
                        help="the controller's name: 1 to 64 letters, digits, '_' or '-', "
                             "starting with a letter (e.g. my-consensus)")
    parser.add_argument("--dir", type=Path, default=Path("."), metavar="DIR",
                        help="where to create NAME/ (default: the current directory)")


def names(name: str) -> tuple[str, str]:
    """The import package and the class name of a controller called ``name``."""
    pkg = name.replace("-", "_").lower()
    cls = "".join(part[:1].upper() + part[1:] for part in re.split(r"[-_]", name) if part)
    return pkg, cls


def problem(name: str) -> str | None:
    """Why ``name`` cannot be a new controller's name, or None."""
    if not NAME_PATTERN.match(name):
        return (f"{name!r} is not a controller name: 1 to 64 letters, digits, '_' or '-', "
                "starting with a letter")
    pkg, _ = names(name)
    if keyword.iskeyword(pkg) or not pkg.isidentifier():
        return f"{name!r} would make the package {pkg!r}, which Python cannot import"
    if name in installed():
        return f"{name!r} is already an installed controller (tether controllers lists them)"
    try:
        taken = importlib.util.find_spec(pkg) is not None
    except (ImportError, ValueError):
        taken = True
    if taken:
        return (f"a module {pkg!r} is already importable here; a package of that name would "
                "shadow it or be shadowed: choose another name")
    return None


def files(name: str) -> dict[str, str]:
    """The new package's files, by path relative to its directory."""
    pkg, cls = names(name)
    fill = {"name": name, "pkg": pkg, "Class": cls}
    return {path.replace("PKG", pkg): Template(text).substitute(fill)
            for path, text in _FILES.items()}


def main(args: argparse.Namespace) -> int:
    name: str = args.name
    why = problem(name)
    if why is not None:
        print(f"tether new-controller: {why}", file=sys.stderr)
        return EXIT_BAD_INPUT
    target: Path = args.dir / name
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        print(f"tether new-controller: {target} exists and is not an empty directory; "
              "nothing written", file=sys.stderr)
        return EXIT_BAD_INPUT
    for rel, text in files(name).items():
        path = target / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    pkg, cls = names(name)
    print(f"Wrote {target}/: pyproject.toml, {pkg}/law.py (class {cls}), scenario.yaml, "
          "tests/test_law.py, README.md")
    print("Next (in Tether's venv):")
    print(f"  pip install -e {target}")
    print(f"  tether validate {target}/scenario.yaml")
    print(f"  tether run {target}/scenario.yaml")
    return EXIT_OK


_PYPROJECT = '''\
# A controller package for Tether: `pip install -e .` registers the controller as
# "$name" (entry-point group tether.controllers), so that a scenario can say `use: $name`.
[build-system]
requires = ["setuptools>=77"]
build-backend = "setuptools.build_meta"

[project]
name = "$name"
version = "0.1.0"
description = "The $name controller for Tether."
readme = "README.md"
requires-python = ">=3.11"
dependencies = ["tether-cosim"]

[project.optional-dependencies]
test = ["pytest"]   # pip install -e '.[test]': the unit tests in tests/

[project.entry-points."tether.controllers"]
$name = "$pkg.law:$Class"

[tool.setuptools]
packages = ["$pkg"]
'''

_INIT = '''\
"""The $name controller for Tether: $pkg.law.$Class."""
'''

_LAW = '''\
"""The $name controller: what one agent does with what its own sensor reads.

Tether builds one $Class per agent, $Class(agent, params), and calls step(reading)
once per tick, in tick order, for the whole run: keep memory between ticks in self.
Read only the reading, self.agent (id, dynamics, dt, sensing_radius, informed, task)
and self.params; for randomness use self.agent.rng (seeded from the scenario's seed and
the agent's id), never the wall clock, `random` or `np.random`: the distributed run must
equal the in-process run bit for bit.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import tether
from pydantic import Field


# Controller["$Class.Params"] tells a type checker what self.params is.
class $Class(tether.Controller["$Class.Params"]):
    """Consensus: u_i = gain * sum_j (p_j - p_i) over the neighbours sensed, at most
    max_speed. (This paragraph is what `tether controllers` shows.)"""

    class Params(tether.Params):
        """The parameters a scenario may set (task.controller.params); checked by
        `tether validate`: unknown keys are errors, and so are values of another type."""

        gain: float = Field(default=0.5, gt=0, description="Consensus gain (1/s).")
        max_speed: float = Field(default=1.0, gt=0, description="Speed limit (m/s).")

    # or "unicycle": [v, w]; "double_integrator": [ax, ay], its velocity in reading.own
    dynamics: ClassVar[tuple[str, ...]] = ("single_integrator",)

    def __init__(self, agent: tether.AgentInfo, params: $Class.Params) -> None:
        super().__init__(agent, params)  # self.agent, self.params
        # An exception here stops the run before tick 0, naming the agent.

    def step(self, reading: tether.Reading) -> tether.Command:
        p = self.params
        # reading.neighbor_rel: (k, 2) array of p_j - p_i, neighbours reading.neighbor_ids
        u = p.gain * reading.neighbor_rel.sum(axis=0)
        speed = float(np.hypot(u[0], u[1]))
        if speed > p.max_speed:
            u = u * (p.max_speed / speed)
        return tether.Command(control=(float(u[0]), float(u[1])))
'''

_SCENARIO = '''\
# Five single integrators in a line, 1 m apart, running the $name controller.
# `use: $pkg.law:$Class` works with the package installed (pip install -e $name) or
# on PYTHONPATH; once installed, `use: $name` works too.
name: $pkg
seed: 0
time: {dt: 0.1, duration: 10.0}
world: {workspace_radius: 6.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: free            # no built-in goal: the generic metrics only
  controller:
    use: $pkg.law:$Class
    params: {gain: 0.5, max_speed: 1.0}
agents:
  - {id: a0, dynamics: single_integrator, start: [-2.0, 0.0]}
  - {id: a1, dynamics: single_integrator, start: [-1.0, 0.2]}
  - {id: a2, dynamics: single_integrator, start: [0.0, 0.0]}
  - {id: a3, dynamics: single_integrator, start: [1.0, -0.2]}
  - {id: a4, dynamics: single_integrator, start: [2.0, 0.0]}
'''

_TEST = '''\
"""Unit tests of the law, on readings made by hand (run: python -m pytest tests)."""

import numpy as np
import tether

from $pkg.law import $Class


def agent() -> tether.AgentInfo:
    return tether.AgentInfo(id="a0", index=0, dynamics="single_integrator", dt=0.1,
                            sensing_radius=2.0, informed=False, task=None,
                            rng=np.random.default_rng(0))


def reading(*rel: tuple[float, float]) -> tether.Reading:
    return tether.Reading(tick=0, t=0.0, neighbor_ids=tuple(f"n{k}" for k in range(len(rel))),
                          neighbor_rel=np.array(rel, dtype=float).reshape(-1, 2),
                          neighbor_heading=np.zeros(len(rel)), obstacle_rel=np.zeros((0, 2)),
                          boundary=np.array([5.0, 0.0]), heading=0.0)


def test_it_moves_towards_its_neighbours() -> None:
    law = $Class(agent(), $Class.Params(gain=0.5))
    assert law.step(reading((1.0, 0.0), (0.0, 0.4))) == tether.Command(control=(0.5, 0.2))


def test_alone_it_stays() -> None:
    law = $Class(agent(), $Class.Params())
    assert law.step(reading()) == tether.Command(control=(0.0, 0.0))
'''

_README = '''\
# $name

A controller for Tether: `$pkg.law.$Class`, registered as
`$name` in the entry-point group `tether.controllers`. From the directory above this
one, in Tether's virtual environment:

```bash
pip install -e $name                   # install it (registers "$name")
tether validate $name/scenario.yaml    # check the scenario and the controller's params
tether run $name/scenario.yaml         # run it distributed; --inprocess for the reference
```

`tether controllers` lists it with its parameters; `python -m pytest $name/tests` runs
its unit tests (pytest comes with the test extra: `pip install -e '$name[test]'`).
Without installing it, `PYTHONPATH=$name tether validate $name/scenario.yaml` works too
(the scenario names the class by import path).
Write the law in `$pkg/law.py`; Tether's docs/controllers.md says what a controller may
read and why it must not read the wall clock or global random state.
'''

_FILES = {
    "pyproject.toml": _PYPROJECT,
    "README.md": _README,
    "PKG/__init__.py": _INIT,
    "PKG/law.py": _LAW,
    "scenario.yaml": _SCENARIO,
    "tests/test_law.py": _TEST,
}
