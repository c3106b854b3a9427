"""Test FMUs, built here from examples/fmu (gcc and the FMI headers of the FMPy wheel):
nothing is downloaded. :func:`fmus` builds every FMU a test asks for once per session."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from scenkit import ROOT

BUILDER = ROOT / "examples" / "fmu" / "build_fmu.py"
# The FMU's variables for Tether's double integrator: control ax, ay; state x, y, vx, vy.
MAPPING: dict[str, Any] = {
    "inputs": {"ax": "ax", "ay": "ay"},
    "outputs": {"x": "x", "y": "y", "vx": "vx", "vy": "vy"},
    "starts": {"x": "x0", "y": "y0", "vx": "vx0", "vy": "vy0"},
    "kind": "double_integrator",
}


def builder() -> ModuleType:
    spec = importlib.util.spec_from_file_location("build_fmu", BUILDER)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Fmus:
    """FMUs by (FMI version, variant), built on first use into one folder."""

    def __init__(self, folder: Path) -> None:
        if shutil.which("gcc") is None:
            pytest.skip("the test FMUs are compiled with gcc, which is not installed")
        self.folder = folder
        self.build = builder().build_fmu
        self.paths: dict[tuple[str, str], Path] = {}

    def __call__(self, variant: str = "ok", fmi: str = "2.0") -> Path:
        key = (fmi, variant)
        if key not in self.paths:
            self.paths[key] = self.build(self.folder / f"di-{fmi[0]}-{variant}.fmu", fmi,
                                         variant, self.folder / "build")
        return self.paths[key]


def fmu_plant(path: Path, **params: Any) -> dict[str, Any]:
    """A scenario's ``dynamics`` for the test FMU at ``path``."""
    return {"use": "fmu", "params": {"path": str(path), **MAPPING, **params}}
