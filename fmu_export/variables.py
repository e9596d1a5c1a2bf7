"""The FMU's variables: names, value references, units, starts; and the C header generated from them.

The value references are defined here once, for a model's number of bearings and actuators
(:class:`ValueReferences`); :func:`c_header` writes them, with the model's dimensions, into
``rotor_fmu_model.h``, which the C shell ``c/rotor_fmu.c`` includes. The module constants below
(``VR_OMEGA``, ``VR_FC``, ``VR_OUTPUTS``, ``VR_EPS``, ``VR_FB``, ``VR_FCTL``, ``VR_X0 + i`` /
``VR_V0 + i`` (the full initial state, DOF order of :class:`plant.model.RotorModel`), ``VR_X + i`` /
``VR_V + i`` (the current full state, read-only), ...) are those of the two-bearing paper rotor;
for any other layout use ``value_references(model)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from fmu_export.sample_layout import sample_slices
from plant.fem import DOF_PER_NODE
from plant.model import RotorModel

MAX_FMU_BEARINGS = 16


@dataclass(frozen=True)
class ValueReferences:
    """Real value references of an FMU with ``n_bearings`` bearings and ``n_actuators`` actuators.

    Inputs Fc at 1.. and the output blocks at 10.. when they fit below the parameters (100), as in
    the two-bearing FMU; larger layouts move them to 300.. and 1000.. (Integer and Boolean
    references are separate name spaces and fixed).
    """

    n_bearings: int
    n_actuators: int

    @property
    def fc(self) -> tuple[int, ...]:
        base = 1 if self.n_actuators <= 9 else 300
        return tuple(range(base, base + self.n_actuators))

    @property
    def _out0(self) -> int:
        nb, na = self.n_bearings, self.n_actuators
        return 10 if 10 + 11 * nb + na <= 100 else 1000

    @property
    def outputs(self) -> tuple[int, ...]:
        return tuple(range(self._out0, self._out0 + 8 * self.n_bearings))

    @property
    def eps(self) -> tuple[int, ...]:
        b = self._out0 + 8 * self.n_bearings
        return tuple(range(b, b + self.n_bearings))

    @property
    def fb(self) -> tuple[int, ...]:
        b = self._out0 + 9 * self.n_bearings
        return tuple(range(b, b + 2 * self.n_bearings))

    @property
    def fctl(self) -> tuple[int, ...]:
        b = self._out0 + 11 * self.n_bearings
        return tuple(range(b, b + self.n_actuators))

    @property
    def sample_outputs(self) -> tuple[int, ...]:
        """Every real output for one getReal per step: motions, eccentricities, film and control forces."""
        return (*self.outputs, *self.eps, *self.fb, *self.fctl)

    def sample_slices(self) -> dict[str, slice]:
        """Where each group sits in ``sample_outputs`` (fmu_export.sample_layout, the one per-sample layout)."""
        return sample_slices(self.n_bearings, self.n_actuators)

    @classmethod
    def of_model_description(cls, md) -> ValueReferences:
        """The layout of a built FMU, from its modelDescription (fmpy's ModelDescription)."""
        names = {v.name for v in md.modelVariables}
        nb = sum(1 for n in names if n.startswith("bearing") and n.endswith(".eps"))
        na = sum(1 for v in md.modelVariables if v.causality == "input" and v.name.startswith("Fc"))
        return cls(nb, na)

    @property
    def gamma_each(self) -> tuple[int, ...]:
        """gamma of actuator a alone (VR_GAMMA sets all of them)."""
        return tuple(range(VR_GAMMA_EACH0, VR_GAMMA_EACH0 + self.n_actuators))


def value_references(model: RotorModel) -> ValueReferences:
    if model.n_bearings > MAX_FMU_BEARINGS:
        raise ValueError(f"{model.n_bearings} bearings: the FMU takes at most {MAX_FMU_BEARINGS}")
    return ValueReferences(model.n_bearings, model.n_actuators)


VR_OMEGA = 0
VR_GAMMA = 100
VR_INIT_AMPLITUDE = 101
VR_INIT_PHASE = 102
VR_MAX_STEP = 103
VR_TOLERANCE = 104
VR_CONTACT_LIMIT = 105
VR_GAMMA_EACH0 = 110  # 110 + a: gamma of actuator a alone
VR_OMEGA_W = 200
VR_OMEGA_NOMINAL = 201
VR_CLEARANCE = 202
VR_X0 = 10000
VR_V0 = 20000
VR_X = 30000  # current state (read-only): x[i], v[i]
VR_V = 40000
# Integer
VRI_INIT_MODE = 0
VRI_SUBSTEPS = 1
VRI_BASIS = 2
VRI_TANGENT_REUSE = 3
# Boolean
VRB_CONTACT = 0
VRB_ADAPTIVE = 1

_PAPER = ValueReferences(2, 2)  # the paper's rotor: 2 bearings, an actuator on each foundation
VR_FC = _PAPER.fc
VR_OUTPUTS = _PAPER.outputs
VR_EPS = _PAPER.eps
VR_FB = _PAPER.fb
VR_FCTL = _PAPER.fctl


def output_names(n_bearings: int) -> tuple[str, ...]:
    """Names of the 8 n_b motion outputs: journal then foundation (y, z) per bearing, then velocities."""
    disp = [f"journal{b + 1}.{c}" for b in range(n_bearings) for c in "yz"]
    disp += [f"foundation{b + 1}.{c}" for b in range(n_bearings) for c in "yz"]
    vel = [f"{name.split('.')[0]}.v{name[-1]}" for name in disp]
    return tuple(disp + vel)


OUTPUT_NAMES = output_names(2)


def c_header(model: RotorModel) -> str:
    """``rotor_fmu_model.h``: the model's dimensions and every value reference, for the C shell."""
    vr = value_references(model)
    nb, na = vr.n_bearings, vr.n_actuators
    lines = [
        "/* rotor_fmu_model.h -- generated by fmu_export.variables.c_header: do not edit. */",
        "#ifndef ROTOR_FMU_MODEL_H", "#define ROTOR_FMU_MODEL_H",
        f"#define NB {nb}    /* bearings */",
        f"#define NA {na}    /* actuators (horizontal force on a foundation mass) */",
        "#define NY (4 * NB + NA)  /* relative (y, z) per bearing, their velocities, u_yf per actuator */",
        "#define NG (2 * NB + NA)  /* film force (y, z) on journal b, then f_c per actuator */",
        "#define NOUT (8 * NB)     /* journal b y z, foundation b y z, then the same velocities */",
        "enum {",
        f"    VR_OMEGA = {VR_OMEGA}, VR_FC0 = {vr.fc[0] if na else 1},",
        f"    VR_OUT0 = {vr.outputs[0]}, VR_EPS0 = {vr.eps[0]}, VR_FB0 = {vr.fb[0]},"
        f" VR_FCTL0 = {vr.fctl[0] if na else vr.fb[-1] + 1},",
        f"    VR_GAMMA = {VR_GAMMA}, VR_AMP = {VR_INIT_AMPLITUDE}, VR_PHASE = {VR_INIT_PHASE},"
        f" VR_MAXSTEP = {VR_MAX_STEP}, VR_TOL = {VR_TOLERANCE}, VR_CLIMIT = {VR_CONTACT_LIMIT},",
        f"    VR_GAMMA_EACH0 = {VR_GAMMA_EACH0},",
        f"    VR_OMEGA_W = {VR_OMEGA_W}, VR_OMEGA_NOM = {VR_OMEGA_NOMINAL}, VR_CLEARANCE = {VR_CLEARANCE},",
        f"    VR_X0 = {VR_X0}, VR_V0 = {VR_V0}, VR_X = {VR_X}, VR_V = {VR_V}",
        "};",
        f"enum {{ VRI_INIT_MODE = {VRI_INIT_MODE}, VRI_SUBSTEPS = {VRI_SUBSTEPS}, VRI_BASIS = {VRI_BASIS},"
        f" VRI_TANGENT_REUSE = {VRI_TANGENT_REUSE} }};",
        f"enum {{ VRB_CONTACT = {VRB_CONTACT}, VRB_ADAPTIVE = {VRB_ADAPTIVE} }};",
        "#endif", "",
    ]
    return "\n".join(lines)


DEFAULT_MAX_STEP = 1e-4  # s (also in set_defaults() of the C shell)
DEFAULT_TOLERANCE = 1e-5  # local error per step, per c_r
DEFAULT_CONTACT_LIMIT = 0.98  # as plant.transient
DEFAULT_TANGENT_REUSE = 4  # base steps per bearing tangent in W (TANGENT_REUSE_DEFAULT in the C shell)


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of modelDescription.xml."""

    name: str
    vr: int
    kind: str  # Real | Integer | Boolean
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: float | int | bool | None = None
    initial: str | None = None
    min: float | int | None = None
    max: float | int | None = None
    depends_on: tuple[str, ...] | None = None  # direct feedthrough for outputs (None: not an output)


def dof_labels(model: RotorModel) -> list[str]:
    """Human-readable name of each DOF in the model's order."""
    labels = []
    names = ("u_y", "u_z", "theta_y", "theta_z")
    for node in range(model.n_nodes):
        where = f"shaft node {node} (x = {model.node_x[node]:.6g} m)"
        labels += [f"{names[i]} of {where}" for i in range(DOF_PER_NODE)]
    for b in range(model.n_bearings):
        if not model.grounded[b]:
            labels += [f"u_y of foundation mass {b + 1}", f"u_z of foundation mass {b + 1}"]
    return labels


def model_variables(model: RotorModel, *, speed_rad_s: float, omega_w: float, x_start) -> list[Variable]:
    """All variables in modelDescription order (index = position + 1)."""
    vr = value_references(model)
    act = [b + 1 for b in model.actuator_bearings]  # the bearing number under each actuator
    v: list[Variable] = [
        Variable("Omega", VR_OMEGA, "Real", "input", "continuous",
                 "shaft speed (held over a communication step; run-ups and coast-downs allowed)",
                 "rad/s", speed_rad_s, min=0.0),
    ]
    for a, b in enumerate(act):
        v.append(Variable(f"Fc{b}", vr.fc[a], "Real", "input", "continuous",
                          f"external horizontal control force on foundation mass {b} (Eq. 10 actuator)", "N", 0.0))
    what = {"journal": "journal", "foundation": "foundation mass"}
    for name, ref in zip(output_names(model.n_bearings), vr.outputs, strict=True):
        part, comp = name.split(".")
        body, b = part.rstrip("0123456789"), part[len(part.rstrip("0123456789")):]
        vel = comp.startswith("v")
        axis = comp[-1]
        ground = " (0: rigid ground)" if body == "foundation" and model.grounded[int(b) - 1] else ""
        desc = f"{'velocity' if vel else 'displacement'} {axis} of {what[body]} {b} (absolute){ground}"
        v.append(Variable(name, ref, "Real", "output", "continuous", desc, "m/s" if vel else "m",
                          depends_on=()))
    for b in range(model.n_bearings):
        v.append(Variable(f"bearing{b + 1}.eps", vr.eps[b], "Real", "output", "continuous",
                          f"eccentricity ratio of journal {b + 1} relative to its foundation mass", "1",
                          depends_on=()))
    for b in range(model.n_bearings):
        for i, axis in enumerate("yz"):
            v.append(Variable(f"bearing{b + 1}.F{axis}", vr.fb[2 * b + i], "Real", "output", "continuous",
                              f"film force {axis} on journal {b + 1} (Eqs. 5-7; the reaction acts on the "
                              "foundation)", "N", depends_on=("Omega",)))
    for a, b in enumerate(act):
        v.append(Variable(f"control{b}.F", vr.fctl[a], "Real", "output", "continuous",
                          f"total horizontal control force on foundation {b}: gamma u_yf^3 + Fc{b}",
                          "N", depends_on=(f"Fc{b}",)))
    v.append(Variable("contact", VRB_CONTACT, "Boolean", "output", "discrete",
                      "true once a journal reached contact_limit (the step then returned fmi2Error)",
                      depends_on=()))
    g = model.gamma_vector()
    v += [
        Variable("gamma", VR_GAMMA, "Real", "parameter", "tunable",
                 "cubic control coefficient: gamma u_yf^3 on each actuated foundation, Eq. (10) "
                 "(negative = hardening); setting it sets every actuator's gamma", "N/m3",
                 float(g[0]) if len(g) else 0.0),
    ]
    for a, b in enumerate(act):
        v.append(Variable(f"gamma{b}", vr.gamma_each[a], "Real", "parameter", "tunable",
                          f"cubic control coefficient of the actuator on foundation {b} alone", "N/m3", float(g[a])))
    v += [
        Variable("init_mode", VRI_INIT_MODE, "Integer", "parameter", "fixed",
                 "initial state: 0 static equilibrium at Omega; 1 equilibrium + init_amplitude along the "
                 "critical whirl mode; 2 the full state x0[i], v0[i]", start=0, min=0, max=2),
        Variable("init_amplitude", VR_INIT_AMPLITUDE, "Real", "parameter", "fixed",
                 "init_mode 1: RMS amplitude of the relative journal-1 orbit, per radial clearance", "1",
                 0.0, min=0.0, max=1.0),
        Variable("init_phase", VR_INIT_PHASE, "Real", "parameter", "fixed",
                 "init_mode 1: phase of the critical mode: w = w_e + 2 Re(phi a e^(i phase))", "rad", 0.0),
        Variable("max_step", VR_MAX_STEP, "Real", "parameter", "fixed",
                 "largest internal step (a communication step is split into ceil(h/max_step) equal steps)",
                 "s", DEFAULT_MAX_STEP, min=1e-9, max=1.0),
        Variable("tolerance", VR_TOLERANCE, "Real", "parameter", "tunable",
                 "local error allowed per internal step in the journal and foundation displacements, per "
                 "radial clearance (steps are halved until met when adaptive)", "1", DEFAULT_TOLERANCE,
                 min=0.0, max=1.0),
        Variable("adaptive", VRB_ADAPTIVE, "Boolean", "parameter", "tunable",
                 "halve internal steps when the embedded error estimate exceeds tolerance", start=True),
        Variable("tangent_reuse", VRI_TANGENT_REUSE, "Integer", "parameter", "fixed",
                 "internal steps (at the full step size) for which the bearing tangent in the Rosenbrock-W "
                 "matrix is kept; 1 = re-evaluate every step (halved steps always re-evaluate)",
                 start=DEFAULT_TANGENT_REUSE, min=1, max=64),
        Variable("contact_limit", VR_CONTACT_LIMIT, "Real", "parameter", "fixed",
                 "eccentricity ratio treated as the bearing wall: reaching it ends the run with fmi2Error",
                 "1", DEFAULT_CONTACT_LIMIT, min=0.0, max=1.0),
        Variable("omega_w", VR_OMEGA_W, "Real", "local", "constant",
                 "instability (Hopf) speed of the exported scenario at gamma = 0", "rad/s", omega_w,
                 initial="exact"),
        Variable("omega_nominal", VR_OMEGA_NOMINAL, "Real", "local", "constant",
                 "nominal speed of the export (the start of Omega)", "rad/s", speed_rad_s, initial="exact"),
        Variable("clearance", VR_CLEARANCE, "Real", "local", "constant", "radial clearance c_r of bearing 1", "m",
                 float(model.bearing.clearance), initial="exact"),
        Variable("substeps", VRI_SUBSTEPS, "Integer", "local", "discrete",
                 "internal steps taken in the last fmi2DoStep", initial="calculated"),
        Variable("basis_index", VRI_BASIS, "Integer", "local", "discrete",
                 "index of the modal basis speed in use (0-based, see the resource file)",
                 initial="calculated"),
    ]
    labels = dof_labels(model)
    for i in range(model.n_dof):
        v.append(Variable(f"x0[{i + 1}]", VR_X0 + i, "Real", "parameter", "fixed",
                          f"init_mode 2: initial {labels[i]}", "rad" if "theta" in labels[i] else "m",
                          float(x_start[i])))
    for i in range(model.n_dof):
        v.append(Variable(f"v0[{i + 1}]", VR_V0 + i, "Real", "parameter", "fixed",
                          f"init_mode 2: initial rate of {labels[i]}",
                          "rad/s" if "theta" in labels[i] else "m/s", 0.0))
    for i in range(model.n_dof):
        v.append(Variable(f"x[{i + 1}]", VR_X + i, "Real", "local", "continuous",
                          f"current {labels[i]} (read-only)", "rad" if "theta" in labels[i] else "m",
                          initial="calculated"))
    for i in range(model.n_dof):
        v.append(Variable(f"v[{i + 1}]", VR_V + i, "Real", "local", "continuous",
                          f"current rate of {labels[i]} (read-only)",
                          "rad/s" if "theta" in labels[i] else "m/s", initial="calculated"))
    return v
