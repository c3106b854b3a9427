"""FMU plants: an FMI 2.0 or 3.0 co-simulation FMU per agent, through FMPy (``use: fmu``).

``params.inputs`` maps the plant's two controls to the FMU's inputs (in order: the
command's first number goes to the first), ``params.outputs`` the state to the FMU's
outputs (x and y at least; theta makes it a plant with heading; any other name is own
state, read by the controller as ``reading.own``), ``params.starts`` a state's start to
the FMU variable (a parameter or input) that sets it in initialisation mode, and
``params.parameters`` other FMU variables to values. Each tick is one ``doStep`` of dt,
or ``substeps`` steps of dt / substeps, at communication points k dt + j h (never
accumulated).

:meth:`Fmu.check` reads the FMU without loading its library (zip, model description,
co-simulation, the mapping against the FMU's variables, a binary for this platform),
then makes one instance in a child process (tether_plants.fmuprobe), so that no FMU
library is ever loaded into an orchestrator that forks services afterwards: the world
loads them in :meth:`Fmu.start`. FMPy is imported only here, at check and start, and is
an optional extra: without it a scenario with an FMU plant is refused by name.
"""

from __future__ import annotations

import atexit
import ctypes
import math
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Sequence
from typing import Any, ClassVar, cast

import numpy as np
from pydantic import Field, model_validator

from tether_core.errors import SimulationError
from tether_core.geometry import FloatArray
from tether_core.params import Params
from tether_core.plants import POSE, Bounds, Dynamics

EXTRA = "FMU plants need FMPy, an optional extra of Tether: pip install 'tether-cosim[fmu]'"
REALS = ("Real", "Float64")
PROBE_TIMEOUT_S = 120.0
_probed: dict[tuple[str, int, int], str] = {}  # (path, mtime, size) -> "" or the failure


class FmuParams(Params):
    """An FMU plant's parameters (docs/dynamics.md, "FMU plants")."""

    path: str = Field(min_length=1, description="The .fmu file; relative: to the scenario "
                      "file's folder.")
    inputs: dict[str, str] = Field(description="The two controls, in order: Tether's name -> "
                                   "the FMU input it sets.")
    outputs: dict[str, str] = Field(description="The state: Tether's name (x, y, theta, "
                                    "own names) -> the FMU output it is read from.")
    starts: dict[str, str] = Field(default_factory=dict, description="A state's start -> "
                                   "the FMU parameter or input set to it at initialisation.")
    parameters: dict[str, float] = Field(default_factory=dict, description="Other FMU "
                                         "variables set at initialisation: name -> value.")
    limits: dict[str, tuple[float, float]] = Field(default_factory=dict, description="A "
                                                   "control's saturation: name -> [lo, hi].")
    substeps: int = Field(1, ge=1, le=10_000, description="doSteps per tick.")
    kind: str | None = Field(None, max_length=100, description="The plant this FMU stands "
                             "for (e.g. double_integrator): controllers made for it accept it.")

    @model_validator(mode="after")
    def _mapping(self) -> FmuParams:
        if len(self.inputs) != 2:
            raise ValueError(f"inputs must map the two controls to FMU inputs, got "
                             f"{len(self.inputs)}: {list(self.inputs)}")
        missing = [n for n in ("x", "y") if n not in self.outputs]
        if missing:
            raise ValueError(f"outputs must map {' and '.join(missing)} to FMU outputs (the "
                             "position the sensors see)")
        unknown = [n for n in self.starts if n not in self.outputs]
        if unknown:
            raise ValueError(f"starts names {unknown}, which outputs does not map: a start "
                             "is that of a state")
        unknown = [n for n in self.limits if n not in self.inputs]
        if unknown:
            raise ValueError(f"limits names {unknown}, which are not controls (inputs)")
        bad = [n for n, (lo, hi) in self.limits.items() if not lo <= hi]
        if bad:
            raise ValueError(f"limits of {bad} have a low above a high")
        return self


class Fmu(Dynamics[FmuParams]):
    """An FMI 2.0/3.0 co-simulation FMU per agent, stepped by FMPy; the FMU integrates."""

    state_from_params: ClassVar[bool] = True  # for `tether dynamics`: see params.outputs

    def __init__(self, params: FmuParams, integrator: str = "euler") -> None:
        super().__init__(params, integrator)
        self.heading = "theta" in params.outputs
        self.state = (*POSE, *(n for n in params.outputs if n not in POSE))
        self.control = cast(tuple[str, str], tuple(params.inputs))
        self.kind = params.kind
        self._instances: list[_Instance] = []
        self._unzipped: str | None = None
        self._tick = 0

    @classmethod
    def resolve_paths(cls, params: dict[str, Any], folder: str) -> dict[str, Any]:
        path = params.get("path")
        if isinstance(path, str) and path and not os.path.isabs(path):
            return {**params, "path": os.path.normpath(os.path.join(folder, path))}
        return params

    def bounds(self) -> Bounds:
        a, b = self.control
        lim = self.params.limits
        return (lim.get(a, (-math.inf, math.inf)), lim.get(b, (-math.inf, math.inf)))

    # -- checks, without loading the FMU's library ------------------------------------
    def check(self, agents: int) -> list[str]:
        path = self.params.path
        try:
            fmpy = _fmpy()
        except ImportError:
            return [EXTRA]
        if not os.path.isfile(path):
            return [f"the FMU {path} does not exist" if not os.path.exists(path)
                    else f"the FMU {path} is not a file"]
        if not zipfile.is_zipfile(path):
            return [f"the FMU {path} is not an FMU: not a zip archive"]
        try:
            md = fmpy.read_model_description(path)
        except Exception as exc:  # FMPy raises what lxml, zipfile and its schemas raise
            detail = "; ".join(getattr(exc, "problems", [])) or f"{type(exc).__name__}: {exc}"
            return [f"the FMU {path} has no valid modelDescription.xml: {detail}"]
        if not md.fmiVersion.startswith(("2.", "3.")):
            return [f"the FMU {path} is FMI {md.fmiVersion}; Tether runs FMI 2.0 and 3.0"]
        if md.coSimulation is None:
            return [f"the FMU {path} has no co-simulation interface (model exchange only); "
                    "Tether steps co-simulation FMUs"]
        problems = self._mapping_problems(md)
        if md.coSimulation.canBeInstantiatedOnlyOncePerProcess and agents > 1:
            problems.append(f"the FMU {path} can be instantiated only once per process, and "
                            f"{agents} agents share it in the world's process")
        binary = _binary(md, fmpy)
        with zipfile.ZipFile(path) as archive:
            if binary not in archive.namelist():
                problems.append(f"the FMU {path} has no binary for this platform ({binary} "
                                "is not in it)")
        if problems:
            return problems
        failure = _probe(path)
        return [failure] if failure else []

    def _mapping_problems(self, md: Any) -> list[str]:
        path, p = self.params.path, self.params
        variables = {v.name: v for v in md.modelVariables}
        out = []
        wants = ([("inputs", k, v, ("input",)) for k, v in p.inputs.items()]
                 + [("outputs", k, v, ("output",)) for k, v in p.outputs.items()]
                 + [("starts", k, v, ("parameter", "input")) for k, v in p.starts.items()]
                 + [("parameters", k, k, ("parameter", "input")) for k in p.parameters])
        for field, key, name, causalities in wants:
            v = variables.get(name)
            have = sorted(n for n, x in variables.items() if x.causality in causalities)
            kinds = " or ".join(causalities)
            if v is None or v.causality not in causalities:
                what = "has no" if v is None else f"has {name!r} as a {v.causality}, not an"
                out.append(f"{field}.{key}: the FMU {path} {what} {kinds} {name!r} (its "
                           f"{kinds}s: {', '.join(have) or 'none'})")
            elif v.type not in REALS:
                out.append(f"{field}.{key}: the FMU {path}'s {name!r} is a {v.type}; Tether "
                           "maps real (Real, Float64) variables")
        return out

    # -- the world's: instances, steps ------------------------------------------------
    def start(self, state: FloatArray, agents: Sequence[str]) -> None:
        fmpy = _fmpy()
        path = self.params.path
        md = fmpy.read_model_description(path)
        self._unzipped = tempfile.mkdtemp(prefix="tether-fmu-")
        atexit.register(shutil.rmtree, self._unzipped, True)  # if close is never called
        fmpy.extract(path, self._unzipped)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        p = self.params
        self._in = [vr[p.inputs[n]] for n in self.control]
        self._out = [vr[p.outputs[n]] for n in self.state if n in p.outputs]
        self._cols = np.array([k for k, n in enumerate(self.state) if n in p.outputs])
        column = {n: k for k, n in enumerate(self.state)}
        fixed = {vr[name]: value for name, value in p.parameters.items()}
        for r, agent in enumerate(agents):
            inst = _Instance(md, self._unzipped, agent)
            self._instances.append(inst)
            values = dict(fixed)
            values.update({vr[var]: float(state[r, column[n]]) for n, var in p.starts.items()})
            inst.initialise(values)
            got = np.array(inst.get(self._out))
            want = state[r, self._cols]
            off = ~np.isclose(got, want, rtol=1e-12, atol=1e-12)
            if np.any(off):
                k = int(np.flatnonzero(off)[0])
                name = [n for n in self.state if n in p.outputs][k]
                raise SimulationError(
                    f"Agent {agent}: after initialisation the FMU {path}'s output "
                    f"{p.outputs[name]!r} ({name}) is {got[k]!r}, and the scenario starts it "
                    f"at {want[k]!r}: map the start to an FMU parameter (params.starts."
                    f"{name}) or start the agent where the FMU starts")
        self._tick = 0

    def advance(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        out = np.zeros_like(state)
        n = self.params.substeps
        h = dt / n
        t0 = self._tick * dt
        for r, inst in enumerate(self._instances):
            inst.set(self._in, control[r].tolist())
            for j in range(n):
                inst.step(t0 + j * h, h)
            out[r, self._cols] = inst.get(self._out)
        self._tick += 1
        return out

    def close(self) -> None:
        for inst in self._instances:
            inst.close()
        self._instances = []
        if self._unzipped is not None:
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None


def _fmpy() -> Any:
    import fmpy  # the optional extra

    return fmpy


def _binary(md: Any, fmpy: Any) -> str:
    """The shared library's path in the FMU for this platform."""
    plat = fmpy.platform_tuple if md.fmiVersion.startswith("3.") else fmpy.platform
    return f"binaries/{plat}/{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"


def _probe(path: str) -> str:
    """"" if one instance of the FMU can be made and initialised, else why not: in a child
    process (the library must not be loaded here), once per file version."""
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size)
    if key not in _probed:
        try:
            done = subprocess.run([sys.executable, "-m", "tether_plants.fmuprobe", path],
                                  capture_output=True, text=True, timeout=PROBE_TIMEOUT_S,
                                  stdin=subprocess.DEVNULL, check=False)
            text = done.stdout.strip() or done.stderr.strip()[-500:]
            _probed[key] = "" if done.returncode == 0 else (
                text or f"the probe of the FMU {path} exited with {done.returncode}")
        except subprocess.TimeoutExpired:
            _probed[key] = (f"the FMU {path} did not instantiate within {PROBE_TIMEOUT_S:g} s")
    return _probed[key]


def probe(path: str) -> str:
    """Make, initialise and free one instance of the FMU (in this process): "" or why not."""
    fmpy = _fmpy()
    unzipped = tempfile.mkdtemp(prefix="tether-fmu-probe-")
    try:
        md = fmpy.read_model_description(path)
        fmpy.extract(path, unzipped)
        inst = _Instance(md, unzipped, "probe")
        try:
            inst.initialise({})
        finally:
            inst.close()
    except Exception as exc:  # what loading a library and an FMU's calls raise
        return f"the FMU {path} cannot be instantiated: {exc}"
    finally:
        shutil.rmtree(unzipped, ignore_errors=True)
    return ""


class _Instance:
    """One FMU instance (FMPy's FMU2Slave or FMU3Slave), its messages kept for errors."""

    def __init__(self, md: Any, unzipped: str, name: str) -> None:
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.name = name
        self.log: list[str] = []
        self.fmi3 = md.fmiVersion.startswith("3.")
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        token = md.instantiationToken if self.fmi3 else md.guid
        self.fmu = self._call("load", lambda: cls(
            guid=token, unzipDirectory=unzipped,
            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name))
        self.live = False
        if self.fmi3:
            self._call("instantiate", lambda: self.fmu.instantiate(logMessage=self._log3))
        else:
            self._callbacks = _callbacks(self.log)  # kept: the FMU holds a pointer to it
            self._call("instantiate", lambda: self.fmu.instantiate(callbacks=self._callbacks))
        self.live = True

    def _log3(self, env: Any, status: int, category: Any, message: Any) -> None:
        _keep(self.log, message)

    def _call(self, what: str, call: Any) -> Any:
        try:
            return call()
        except Exception as exc:
            said = f" (the FMU said: {' | '.join(self.log[-3:])})" if self.log else ""
            raise SimulationError(f"agent {self.name}'s FMU failed to {what}: "
                                  f"{type(exc).__name__}: {exc}{said}") from None

    def initialise(self, values: dict[int, float]) -> None:
        if self.fmi3:
            self._call("enter initialisation", lambda: self.fmu.enterInitializationMode(
                startTime=0.0))
        else:
            self._call("set up", lambda: self.fmu.setupExperiment(startTime=0.0))
            self._call("enter initialisation", self.fmu.enterInitializationMode)
        if values:
            self.set(list(values), list(values.values()))
        self._call("exit initialisation", self.fmu.exitInitializationMode)

    def set(self, refs: list[int], values: list[float]) -> None:
        setter = self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal
        self._call("set its inputs", lambda: setter(refs, values))

    def get(self, refs: list[int]) -> list[float]:
        getter = self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal
        return list(self._call("get its outputs", lambda: getter(refs)))

    def step(self, t: float, h: float) -> None:
        done = self._call(f"step from t = {t:g} s", lambda: self.fmu.doStep(
            currentCommunicationPoint=t, communicationStepSize=h))
        if self.fmi3 and done[1]:  # terminateSimulation
            raise SimulationError(f"agent {self.name}'s FMU asked to end the simulation at "
                                  f"t = {t:g} s")

    def close(self) -> None:
        if not self.live:
            return
        self.live = False
        _LOGS.pop(id(self.log), None)
        try:
            self.fmu.terminate()
        except Exception:  # an instance that failed may refuse; it is freed all the same
            self.log.append("terminate failed")
        try:
            self.fmu.freeInstance()
        except Exception:
            self.log.append("freeInstance failed")


# FMI 2 messages: FMPy's C proxy (which formats the printf-style message) keeps one Python
# logger for the whole process, so one logger routes every instance's messages by the
# componentEnvironment each instance's callbacks carry: the id of its log.
_LOGS: dict[int, list[str]] = {}
_LOGGER: list[Any] = []  # the one ctypes logger, made at first use, kept alive


def _keep(log: list[str], message: Any) -> None:
    """Called from C: must not raise. The last ten messages are kept."""
    log.append(message.decode(errors="replace") if isinstance(message, bytes) else str(message))
    del log[:-10]


def _route(env: Any, instance: Any, status: int, category: Any, message: Any) -> None:
    log = _LOGS.get(env or 0)
    if log is not None:
        _keep(log, message)


def _callbacks(log: list[str]) -> Any:
    """FMI 2's callback functions, the FMU's messages going to ``log``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    if not _LOGGER:
        _LOGGER.append(fmi2CallbackLoggerTYPE(_route))
    _LOGS[id(log)] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER[0]
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = id(log)
    addLoggerProxy(ctypes.byref(cb))
    return cb
