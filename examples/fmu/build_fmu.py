"""Build the example FMU plant, a 2-D double integrator, as an FMI 2.0 or 3.0
co-simulation FMU: C compiled with gcc against the FMI headers inside the FMPy wheel
(fmpy/c-code), zipped with its modelDescription.xml. No network, no other tool.

    python examples/fmu/build_fmu.py                 # examples/fmu/double_integrator.fmu
    python examples/fmu/build_fmu.py OUT.fmu --fmi 3.0
    python examples/fmu/build_fmu.py OUT.fmu --variant fails   # a broken one (tests)

The model: parameters x0, y0, vx0, vy0 (the start, copied into the state when
initialisation ends); inputs ax, ay; outputs x, y, vx, vy; each doStep(t, h) is explicit
Euler, x += h vx, y += h vy, vx += h ax, vy += h ay (the old v for x): the built-in
double_integrator's step, bit for bit (-ffp-contract=off: no fused multiply-add).

Broken variants, for Tether's tests of what validation refuses: mismatch (the variables
renamed), me_only (model exchange only), no_binary, wrong_id (the library named
otherwise), missing_sym (no fmi*DoStep), fails (doStep fails after 5 steps), bad_guid,
bad_xml, no_md (no modelDescription.xml), not_zip.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
MODEL_ID = "DoubleIntegrator2D"
GUID = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
NAMES_OK = ("x0", "y0", "vx0", "vy0", "ax", "ay", "x", "y", "vx", "vy")
NAMES_MISMATCH = ("px0", "py0", "ux0", "uy0", "thrust_x", "thrust_y", "px", "py", "ux", "uy")
FAIL_AFTER = 5
VARIANTS = ("ok", "mismatch", "me_only", "no_binary", "wrong_id", "missing_sym", "fails",
            "bad_guid", "bad_xml", "no_md", "not_zip")
# The functions fmi2.c / fmi3.c define; every other one of the standard gets a stub, since
# FMPy resolves them all when it loads the library.
IMPLEMENTED = {
    "2": {"fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
          "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
          "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
          "fmi2SetReal", "fmi2DoStep"},
    "3": {"fmi3GetVersion", "fmi3SetDebugLogging", "fmi3InstantiateCoSimulation",
          "fmi3FreeInstance", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode",
          "fmi3EnterStepMode", "fmi3Terminate", "fmi3Reset", "fmi3GetFloat64",
          "fmi3SetFloat64", "fmi3DoStep"},
}


def header_dir() -> Path:
    """The FMI headers FMPy ships (fmpy/c-code)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise RuntimeError(f"the FMI headers are not in {d}")
    return d


def _stubs(major: str, omit: tuple[str, ...] = ()) -> str:
    """Every other function of the standard, returning fmiError (3) or NULL; compiled
    without the header, so that the (void) signatures do not clash with its prototypes."""
    text = (header_dir() / f"fmi{major}Functions.h").read_text()
    names = set(re.findall(rf"#define\s+(fmi{major}\w+)\s+fmi{major}FullName\(", text))
    out = ["/* generated stubs */"]
    for n in sorted(names - IMPLEMENTED[major] - set(omit)):
        out.append(f"void* {n}(void) {{ return 0; }}" if "Instantiate" in n
                   else f"int {n}(void) {{ return 3; }}")
    return "\n".join(out) + "\n"


FMI2_VARIABLE = ('    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}"'
                 '{variability}>{real}</ScalarVariable>')
FMI2 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{guid}"
  generationTool="tether examples/fmu/build_fmu.py" variableNamingConvention="flat"
  numberOfEventIndicators="0">
{kinds}  <DefaultExperiment startTime="0.0" stepSize="0.01"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
FMI3 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{model}" instantiationToken="{guid}"
  generationTool="tether examples/fmu/build_fmu.py" variableNamingConvention="flat">
{kinds}  <DefaultExperiment startTime="0.0" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent"
      variability="continuous"/>
{variables}
  </ModelVariables>
  <ModelStructure>
{outputs}
{initial}
  </ModelStructure>
</fmiModelDescription>
"""


def _kinds(fmi: str, cs: bool, me: bool) -> str:
    out = f'  <ModelExchange modelIdentifier="{MODEL_ID}"/>\n' if me else ""
    if cs:
        memory = ' canNotUseMemoryManagementFunctions="true"' if fmi == "2" else ""
        out += (f'  <CoSimulation modelIdentifier="{MODEL_ID}"'
                f' canHandleVariableCommunicationStepSize="true"{memory}'
                ' canBeInstantiatedOnlyOncePerProcess="false"/>\n')
    return out


def model_description(fmi: str, names: tuple[str, ...], cs: bool = True,
                      me: bool = False) -> str:
    """modelDescription.xml: parameters names[0:4], inputs names[4:6], outputs names[6:]."""
    roles = ["parameter"] * 4 + ["input"] * 2 + ["output"] * 4
    if fmi == "2":
        variables = []
        for vr, (name, causality) in enumerate(zip(names, roles, strict=True)):
            variability = {"parameter": ' variability="fixed" initial="exact"',
                           "input": ' variability="continuous"',
                           "output": ' variability="continuous" initial="calculated"'}
            real = '<Real/>' if causality == "output" else '<Real start="0.0"/>'
            variables.append(FMI2_VARIABLE.format(name=name, vr=vr, causality=causality,
                                                  variability=variability[causality],
                                                  real=real))
        unknowns = "\n".join(f'      <Unknown index="{k}"/>' for k in range(7, 11))
        return FMI2.format(model=MODEL_ID, guid=GUID, kinds=_kinds(fmi, cs, me),
                           variables="\n".join(variables), unknowns=unknowns)
    variables = []
    for vr, (name, causality) in enumerate(zip(names, roles, strict=True)):
        extra = {"parameter": ' variability="fixed" start="0.0"', "input": ' start="0.0"',
                 "output": ""}[causality]
        variables.append(f'    <Float64 name="{name}" valueReference="{vr}" '
                         f'causality="{causality}"{extra}/>')
    return FMI3.format(model=MODEL_ID, guid=GUID, kinds=_kinds(fmi, cs, me),
                       variables="\n".join(variables),
                       outputs="\n".join(f'    <Output valueReference="{k}"/>'
                                         for k in range(6, 10)),
                       initial="\n".join(f'    <InitialUnknown valueReference="{k}"/>'
                                         for k in range(6, 10)))


def compile_library(out: Path, fmi: str, guid: str = GUID, defines: tuple[str, ...] = (),
                    omit: tuple[str, ...] = ()) -> None:
    """gcc the model (fmi2.c or fmi3.c) and the stubs into a shared library."""
    cc = os.environ.get("CC", "gcc")
    with tempfile.TemporaryDirectory() as tmp:
        stubs = Path(tmp) / "stubs.c"
        stubs.write_text(_stubs(fmi, omit))
        subprocess.run([cc, "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-std=gnu99",
                        "-Wall", f"-I{header_dir()}", f"-I{HERE}", f'-DMODEL_GUID="{guid}"',
                        *(f"-D{d}" for d in defines), "-o", str(out),
                        str(HERE / f"fmi{fmi}.c"), str(stubs)], check=True)


_LIBRARIES: dict[tuple[str, str, tuple[str, ...]], Path] = {}


def build_fmu(dest: str | Path, fmi: str = "2.0", variant: str = "ok",
              workdir: str | Path | None = None) -> Path:
    """Write the FMU of ``variant`` to ``dest``; its libraries are compiled once per
    process (per FMI version, GUID and defines), into ``workdir`` (default: a temporary
    folder next to ``dest``)."""
    if variant not in VARIANTS:
        raise ValueError(f"{variant!r} is not one of {VARIANTS}")
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    if variant == "not_zip":
        dest.write_bytes(b"this is not a zip file\n" * 10)
        return dest
    major = fmi[0]
    names = NAMES_MISMATCH if variant == "mismatch" else NAMES_OK
    md = model_description(major, names, cs=variant != "me_only", me=variant == "me_only")
    if variant == "bad_xml":
        md = md.replace("</ModelVariables>", "</ModelVariablez>")
    defines = ((f"FAIL_AFTER={FAIL_AFTER}",) if variant == "fails" else
               ("OMIT_DOSTEP",) if variant == "missing_sym" else ())
    omit = (f"fmi{major}DoStep",) if variant == "missing_sym" else ()
    guid = "{00000000-0000-4000-8000-0000000000ba}" if variant == "bad_guid" else GUID
    key = (major, guid, defines)
    library = _LIBRARIES.get(key)
    if library is None or not library.exists():
        folder = Path(workdir) if workdir else dest.parent / ".fmu-build"
        folder.mkdir(parents=True, exist_ok=True)
        library = folder / f"lib-{major}-{len(_LIBRARIES)}.so"
        compile_library(library, major, guid, defines, omit)
        _LIBRARIES[key] = library
    import fmpy  # the folder FMPy looks in: FMI 2 linux64, FMI 3 x86_64-linux

    platform = fmpy.platform if major == "2" else fmpy.platform_tuple
    tmp = dest.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        if variant != "no_md":
            z.writestr("modelDescription.xml", md)
        if variant != "no_binary":
            name = "WrongName" if variant == "wrong_id" else MODEL_ID
            z.write(library, f"binaries/{platform}/{name}{fmpy.sharedLibraryExtension}")
    os.replace(tmp, dest)
    return dest


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("out", type=Path, nargs="?", default=HERE / "double_integrator.fmu",
                        help="the .fmu file to write (default: examples/fmu/"
                        "double_integrator.fmu, scenarios/fmu_formation.yaml's plant)")
    parser.add_argument("--fmi", choices=("2.0", "3.0"), default="2.0")
    parser.add_argument("--variant", choices=VARIANTS, default="ok")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as work:
        path = build_fmu(args.out, args.fmi, args.variant, work)
    print(f"FMI {args.fmi} {args.variant} -> {path} ({path.stat().st_size} B)")


if __name__ == "__main__":
    main()
