"""Generate the plant FMU (FMI 2.0 Co-Simulation) from a scenario.

Only data is generated: ``resources/plant.bin`` (the assembled model in a real block-modal basis,
see :mod:`fmu_export.modal`) and ``modelDescription.xml``. The C shell ``c/rotor_fmu.c`` is fixed;
it is copied to ``sources/`` (with the FMI 2 headers, so ``fmpy compile`` can rebuild the binary on
another platform) and compiled with the system C compiler into ``binaries/<platform>/rotor.so``.

The GUID is deterministic: a name-based UUID of the model data, the C source and the generator
version. The same scenario and options always give the same GUID, a changed model or shell a new
one, so "is this FMU stale?" is a string comparison (the shell also refuses a resource file whose
GUID differs from the one the importer passes).
"""

from __future__ import annotations

import hashlib
import math
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from fmu_export.modal import BasisPoint, basis_point, n_g, n_out, n_y, output_values
from fmu_export.variables import Variable, c_header, model_variables
from plant.linear import instability_speed
from plant.model import RotorModel, build_model
from plant.scenario import Scenario

GENERATOR = "rotor-cosim fmu_export 1"
MODEL_IDENTIFIER = "rotor"
DATA_MAGIC = b"ROTORFMU"
DATA_VERSION = 2
MODEL_HEADER = "rotor_fmu_model.h"  # generated from fmu_export.variables into sources/
# The modal data is dense: V and V^-1 are (2n)^2 doubles per basis speed, 64 MB for 500 DOFs at the
# six default basis speeds (a 100-element shaft on 4 bearings has 412 DOFs).
MAX_DOF = 500
_GUID_NAMESPACE = uuid.UUID("6f1d2c6e-3c38-4c55-9a5e-5b1f3d1e7a42")
UNITS = {  # name: SI base-unit exponents
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N/m3": {"kg": 1, "m": -2, "s": -2}, "rad/s": {"rad": 1, "s": -1}, "rad": {"rad": 1},
    "s": {"s": 1}, "1": {},
}
LOG_CATEGORIES = (
    ("logEvents", "initialization, modal-basis switches"),
    ("logStatusWarning", "warnings"),
    ("logStatusError", "errors (always logged): contact, rejected values, failed initialization"),
    ("logAll", "everything"),
)


class FMUBuildError(RuntimeError):
    """The FMU could not be generated or compiled."""


@dataclass(frozen=True)
class PlantData:
    """Everything written to resources/plant.bin."""

    model: RotorModel
    nominal_speed_rad_s: float
    instability_speed_rad_s: float
    basis: tuple[BasisPoint, ...]


def platform_dir() -> str:
    """FMI 2 platform folder of this machine (binaries/<platform>)."""
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = platform.system()
    if system == "Linux":
        return "linux" + bits
    if system == "Darwin":
        return "darwin" + bits
    if system == "Windows":
        return "win" + bits
    raise FMUBuildError(f"unsupported platform {system!r}")


def shell_source() -> Path:
    """The fixed C shell shipped with the package."""
    return Path(str(resources.files("fmu_export") / "c" / "rotor_fmu.c"))


def fmi2_header_dir() -> Path:
    """fmpy's copy of the FMI 2.0 headers."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise FMUBuildError(f"FMI 2 headers not found in {d}")
    return d


def default_basis_speeds(nominal: float) -> tuple[float, ...]:
    """Basis speeds when none are given: the nominal speed and a coarse run-up grid around it."""
    return tuple(sorted({nominal, *(nominal * f for f in (0.5, 0.75, 1.25, 1.5, 2.0))}))


def plant_data(scenario: Scenario, *, speed_rad_s: float | None = None,
               basis_speeds: Sequence[float] | None = None) -> PlantData:
    """Assemble the model and compute the modal data at every basis speed."""
    model = build_model(scenario)
    if model.n_dof > MAX_DOF:
        raise FMUBuildError(f"{model.n_dof} DOFs: the FMU keeps dense modal data (2 (2n)^2 doubles per basis "
                            f"speed), use at most {MAX_DOF} DOFs (4 per shaft node, 2 per foundation mass)")
    omega_w = instability_speed(model).speed_rad_s
    nominal = omega_w if speed_rad_s is None else float(speed_rad_s)
    if not (math.isfinite(nominal) and nominal > 0):
        raise FMUBuildError(f"speed_rad_s = {speed_rad_s!r} must be a positive finite number")
    speeds = default_basis_speeds(nominal) if basis_speeds is None else tuple(sorted({float(s) for s in basis_speeds}))
    if not speeds or any(not (math.isfinite(s) and s > 0) for s in speeds):
        raise FMUBuildError(f"basis speeds {basis_speeds!r} must be positive finite numbers")
    x_prev = None
    # march outward from the nominal speed so every Newton solve starts warm
    order = sorted(range(len(speeds)), key=lambda i: abs(speeds[i] - nominal))
    by_index: dict[int, BasisPoint] = {}
    for i in order:
        bp = basis_point(model, speeds[i], x_prev)
        by_index[i] = bp
        x_prev = bp.w_eq[: model.n_dof]
    points = [by_index[i] for i in range(len(speeds))]
    return PlantData(model, nominal, float(omega_w), tuple(points))


def _f8(a) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def pack_data(data: PlantData, guid: str) -> bytes:
    """The binary resource file parsed by load_data() in the C shell (little-endian)."""
    m = data.model
    n, ns = m.n_dof, 2 * m.n_dof
    nr = data.basis[0].Rv.shape[0]
    head = DATA_MAGIC + struct.pack("<I", DATA_VERSION)
    ny, ng, no = n_y(m), n_g(m), n_out(m)
    ints = [n, ns, len(data.basis), nr, ny, ng, no, m.n_bearings, m.n_actuators]
    head += struct.pack("<9i", *[int(i) for i in ints])
    g = guid.encode("ascii")
    if len(g) > 64:
        raise FMUBuildError("GUID too long")
    head += g + b"\0" * (64 - len(g))
    assert len(head) == 112
    maps = [*m.journal_dofs.ravel(), *m.foundation_dofs.ravel(), *m.actuator_dofs]  # -1: rigid ground
    head += struct.pack(f"<{len(maps)}i", *[int(i) for i in maps])
    parts = [_f8([1.0, data.nominal_speed_rad_s, data.instability_speed_rad_s]), _f8(m.gamma_vector()),
             _f8(m.clearances), _f8([b.force_scale for b in m.bearings]),
             _f8(m.K.toarray()), _f8(m.f_gravity)]
    for bp in data.basis:
        parts += [
            _f8([bp.speed_rad_s]), _f8(bp.w_eq), _f8(bp.blocks.transpose(1, 2, 0).reshape(-1)),
            _f8(bp.V), _f8(bp.V_inv),
            _f8(bp.U.T), _f8(bp.C), _f8(bp.y_eq), _f8(bp.O), _f8(output_values(m, bp.w_eq)), _f8(bp.e),
            _f8(bp.J), _f8(bp.Ug.T), _f8(bp.Rv), _f8(bp.mode.real), _f8(bp.mode.imag),
        ]
    body = b"".join(parts)
    assert len(body) % 8 == 0 and len(body) // 8 == 3 + m.n_actuators + 2 * m.n_bearings + n * n + n + len(
        data.basis) * (1 + 3 * ns + 2 * ns * ns + ng * ns + ny * ns + ny + no * ns + no + ns + ng * ny
                       + 2 * nr * ns + 2 * ns)
    return head + body


def model_guid(data: PlantData, source: bytes) -> str:
    """Deterministic GUID: UUID5 of the packed model data, the C sources and the generator version."""
    digest = hashlib.sha256(pack_data(data, "") + source + c_header(data.model).encode()
                            + GENERATOR.encode()).hexdigest()
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest)) + "}"


def _num(x: float | int | bool) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def model_description(data: PlantData, guid: str, variables: list[Variable]) -> str:
    """modelDescription.xml (FMI 2.0 CS) with units, log categories and the full ModelStructure."""
    sc = data.model.scenario
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    desc = (f"rotor-foundation system on short fluid-film bearings (scenario {sc.name!r}, "
            f"{data.model.n_dof} DOFs, omega_w = {data.instability_speed_rad_s:.6f} rad/s)")
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr("rotor-cosim plant: " + sc.name)} '
           f'guid="{guid}" description={quoteattr(desc)} generationTool="{GENERATOR}" '
           'variableNamingConvention="structured" numberOfEventIndicators="0">',
           f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" '
           'canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true" '
           'providesDirectionalDerivative="false" canInterpolateInputs="false" maxOutputDerivativeOrder="0" '
           'canBeInstantiatedOnlyOncePerProcess="false" needsExecutionTool="false">',
           '    <SourceFiles>', '      <File name="rotor_fmu.c"/>', '    </SourceFiles>',
           '  </CoSimulation>', '  <UnitDefinitions>']
    for name, exps in UNITS.items():
        attrs = "".join(f' {k}="{v}"' for k, v in exps.items())
        out += [f'    <Unit name="{name}">', f'      <BaseUnit{attrs}/>']
        if name == "rad/s":
            out.append('      <DisplayUnit name="rpm" factor="9.549296585513721"/>')
        out.append('    </Unit>')
    out += ['  </UnitDefinitions>', '  <LogCategories>']
    out += [f'    <Category name="{n}" description={quoteattr(d)}/>' for n, d in LOG_CATEGORIES]
    out += ['  </LogCategories>',
            '  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.0001"/>',
            '  <ModelVariables>']
    for i, v in enumerate(variables):
        attrs = (f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}" '
                 f'variability="{v.variability}"')
        if v.initial:
            attrs += f' initial="{v.initial}"'
        attrs += f" description={quoteattr(v.description)}"
        inner = ""
        if v.unit is not None and v.kind == "Real":
            inner += f' unit="{v.unit}"'
        if v.min is not None:
            inner += f' min="{_num(v.min)}"'
        if v.max is not None:
            inner += f' max="{_num(v.max)}"'
        if v.start is not None:
            inner += f' start="{_num(v.start)}"'
        out.append(f'    <!-- index {i + 1} -->')
        out.append(f'    <ScalarVariable {attrs}>\n      <{v.kind}{inner}/>\n    </ScalarVariable>')
    out += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    outputs = [v for v in variables if v.causality == "output"]
    for v in outputs:
        deps = " ".join(str(index[d]) for d in v.depends_on or ())
        out.append(f'      <Unknown index="{index[v.name]}" dependencies="{deps}"/>')
    out += ['    </Outputs>', '    <InitialUnknowns>']
    out += [f'      <Unknown index="{index[v.name]}"/>' for v in outputs]
    out += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(out)


def compile_shell(source: Path, include_dir: Path, out_lib: Path, *, cc: str | None = None) -> None:
    """Compile the C shell into a shared library with the system compiler (portable, AVX2 clones)."""
    cc = cc or os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise FMUBuildError(f"C compiler {cc!r} not found (set CC or install gcc)")
    cmd = [cc, "-O3", "-std=gnu99", "-ffp-contract=fast", "-fPIC", "-shared", "-Wall", "-Wextra",
           "-Werror=implicit-function-declaration",
           f"-I{include_dir}", str(source), "-o", str(out_lib), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FMUBuildError(f"compiling the FMU failed:\n{' '.join(cmd)}\n{proc.stderr}")


def build_fmu(scenario: Scenario, out_path: str | os.PathLike, *, speed_rad_s: float | None = None,
              basis_speeds: Sequence[float] | None = None, cc: str | None = None) -> Path:
    """Write the plant FMU for ``scenario`` to ``out_path`` and return its path.

    ``speed_rad_s``: nominal speed (start value of the input Omega; default: the instability
    speed omega_w). ``basis_speeds``: speeds at which the modal basis is stored (default: the
    nominal speed and 0.5, 0.75, 1.25, 1.5, 2 times it). Runs at a basis speed take the fast path;
    any other speed is exact too (the gyroscopic difference is added to the vector field), at about
    twice the cost per step. ``cc``: C compiler (default ``$CC`` or gcc).
    """
    out = Path(out_path)
    if out.suffix != ".fmu":
        raise FMUBuildError(f"output {str(out)!r} must end in .fmu")
    data = plant_data(scenario, speed_rad_s=speed_rad_s, basis_speeds=basis_speeds)
    src = shell_source()
    source_bytes = src.read_bytes()
    guid = model_guid(data, source_bytes)
    k_nom = int(np.argmin([abs(b.speed_rad_s - data.nominal_speed_rad_s) for b in data.basis]))
    variables = model_variables(data.model, speed_rad_s=data.nominal_speed_rad_s,
                                omega_w=data.instability_speed_rad_s, x_start=data.basis[k_nom].w_eq)
    xml = model_description(data, guid, variables)
    headers = fmi2_header_dir()
    with tempfile.TemporaryDirectory(prefix="rotor_fmu_") as tmp:
        root = Path(tmp)
        (root / "resources").mkdir()
        (root / "sources").mkdir()
        bindir = root / "binaries" / platform_dir()
        bindir.mkdir(parents=True)
        (root / "modelDescription.xml").write_text(xml, encoding="utf-8")
        (root / "resources" / "plant.bin").write_bytes(pack_data(data, guid))
        shutil.copy(src, root / "sources" / "rotor_fmu.c")
        (root / "sources" / MODEL_HEADER).write_text(c_header(data.model), encoding="ascii")
        for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copy(headers / h, root / "sources" / h)
        ext = {"linux": ".so", "darwin": ".dylib", "win": ".dll"}[platform_dir().rstrip("0123456789")]
        compile_shell(root / "sources" / "rotor_fmu.c", root / "sources", bindir / (MODEL_IDENTIFIER + ext), cc=cc)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp_zip = out.with_suffix(".fmu.part")
        with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():  # fixed timestamps: same inputs, same archive
                    info = zipfile.ZipInfo(path.relative_to(root).as_posix(), date_time=(2000, 1, 1, 0, 0, 0))
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = (0o755 if path.suffix in (".so", ".dylib", ".dll") else 0o644) << 16
                    zf.writestr(info, path.read_bytes())
        os.replace(tmp_zip, out)
    return out
