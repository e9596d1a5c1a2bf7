"""The FMU's variables: names, value references (mirroring ``c/rotor_fmu.c``), units, starts.

The co-simulation master can use these constants instead of parsing modelDescription.xml:
``VR_OMEGA``, ``VR_FC``, ``VR_OUTPUTS`` (journal/foundation displacements and velocities),
``VR_EPS``, ``VR_FB``, ``VR_X0 + i`` / ``VR_V0 + i`` (the full initial state, DOF order of
:class:`plant.model.RotorModel`), ``VR_X + i`` / ``VR_V + i`` (the current full state, read-only),
and so on.
"""

from __future__ import annotations

from dataclasses import dataclass

from plant.fem import DOF_PER_NODE
from plant.model import RotorModel

# Real value references (keep in sync with the enum in c/rotor_fmu.c)
VR_OMEGA = 0
VR_FC = (1, 2)
VR_OUTPUTS = tuple(range(10, 26))
VR_EPS = (26, 27)
VR_FB = (28, 29, 30, 31)
VR_FCTL = (32, 33)
VR_GAMMA = 100
VR_INIT_AMPLITUDE = 101
VR_INIT_PHASE = 102
VR_MAX_STEP = 103
VR_TOLERANCE = 104
VR_CONTACT_LIMIT = 105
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

OUTPUT_NAMES = (
    "journal1.y", "journal1.z", "journal2.y", "journal2.z",
    "foundation1.y", "foundation1.z", "foundation2.y", "foundation2.z",
    "journal1.vy", "journal1.vz", "journal2.vy", "journal2.vz",
    "foundation1.vy", "foundation1.vz", "foundation2.vy", "foundation2.vz",
)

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
    for b in range(2):
        labels += [f"u_y of foundation mass {b + 1}", f"u_z of foundation mass {b + 1}"]
    return labels


def model_variables(model: RotorModel, *, speed_rad_s: float, omega_w: float, x_start) -> list[Variable]:
    """All variables in modelDescription order (index = position + 1)."""
    v: list[Variable] = [
        Variable("Omega", VR_OMEGA, "Real", "input", "continuous",
                 "shaft speed (held over a communication step; run-ups and coast-downs allowed)",
                 "rad/s", speed_rad_s, min=0.0),
        Variable("Fc1", VR_FC[0], "Real", "input", "continuous",
                 "external horizontal control force on foundation mass 1 (Eq. 10 actuator)", "N", 0.0),
        Variable("Fc2", VR_FC[1], "Real", "input", "continuous",
                 "external horizontal control force on foundation mass 2 (Eq. 10 actuator)", "N", 0.0),
    ]
    what = {"journal": "journal", "foundation": "foundation mass"}
    for name, vr in zip(OUTPUT_NAMES, VR_OUTPUTS, strict=True):
        part, comp = name.split(".")
        body, b = part.rstrip("12"), part[-1]
        vel = comp.startswith("v")
        axis = comp[-1]
        desc = f"{'velocity' if vel else 'displacement'} {axis} of {what[body]} {b} (absolute)"
        v.append(Variable(name, vr, "Real", "output", "continuous", desc, "m/s" if vel else "m",
                          depends_on=()))
    for b in range(2):
        v.append(Variable(f"bearing{b + 1}.eps", VR_EPS[b], "Real", "output", "continuous",
                          f"eccentricity ratio of journal {b + 1} relative to its foundation mass", "1",
                          depends_on=()))
    for b in range(2):
        for i, axis in enumerate("yz"):
            v.append(Variable(f"bearing{b + 1}.F{axis}", VR_FB[2 * b + i], "Real", "output", "continuous",
                              f"film force {axis} on journal {b + 1} (Eqs. 5-7; the reaction acts on the "
                              "foundation)", "N", depends_on=("Omega",)))
    for b in range(2):
        v.append(Variable(f"control{b + 1}.F", VR_FCTL[b], "Real", "output", "continuous",
                          f"total horizontal control force on foundation {b + 1}: gamma u_yf^3 + Fc{b + 1}",
                          "N", depends_on=(f"Fc{b + 1}",)))
    v.append(Variable("contact", VRB_CONTACT, "Boolean", "output", "discrete",
                      "true once a journal reached contact_limit (the step then returned fmi2Error)",
                      depends_on=()))
    v += [
        Variable("gamma", VR_GAMMA, "Real", "parameter", "tunable",
                 "cubic control coefficient: gamma u_yf^3 on each foundation, Eq. (10) "
                 "(negative = hardening)", "N/m3", float(model.gamma)),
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
        Variable("clearance", VR_CLEARANCE, "Real", "local", "constant", "radial clearance c_r", "m",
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
