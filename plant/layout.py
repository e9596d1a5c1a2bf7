"""General rotor geometry: shaft sections, rigid disks, short bearings on foundations, actuators (SI).

A :class:`RotorLayout` is what :class:`plant.model.RotorModel` assembles. It is read from the
general scenario format (``[[sections]]``, ``[[disks]]``, ``[[bearings]]``, ``[[actuators]]``, see
the README's scenario table) or derived from the paper's one-disk format (:func:`legacy_layout`),
so the paper's rotor is one instance of it. Positions are axial coordinates x in metres from the
shaft's left end. Every mass property is resolved here (disks and journal sleeves from their
geometry, or given directly), so the model only adds up matrices.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from plant.scenario_check import ScenarioError, check_number, check_table

MAX_BEARINGS = 16
MAX_ELEMENTS = 4096


@dataclass(frozen=True)
class Material:
    youngs_modulus: float  # E, Pa
    poisson_ratio: float  # nu, -
    density: float  # rho, kg/m^3


@dataclass(frozen=True)
class ShaftSection:
    """A uniform (solid or hollow) circular shaft section, meshed into ``elements`` equal elements."""

    length: float
    outer_diameter: float
    inner_diameter: float
    material: Material
    elements: int


@dataclass(frozen=True)
class RigidBody:
    """Mass properties of a rigid disk or journal sleeve on one shaft node."""

    mass: float  # kg
    polar_inertia: float  # I_p, kg m^2
    diametral_inertia: float  # I_d, kg m^2


@dataclass(frozen=True)
class DiskSpec:
    position: float  # x, m
    body: RigidBody


@dataclass(frozen=True)
class FoundationSpec:
    """The foundation mass under one bearing: y (horizontal) and z (vertical) springs and dampers."""

    mass: float  # kg
    stiffness_y: float  # N/m
    stiffness_z: float
    damping_y: float  # N s/m
    damping_z: float


@dataclass(frozen=True)
class BearingSpec:
    """A short (Ocvirk) fluid-film bearing at ``position``; ``foundation`` None = rigid ground."""

    position: float  # x, m
    length: float  # L_b, m
    radial_clearance: float  # c_r, m
    viscosity: float  # mu, Pa s
    journal_diameter: float  # d_b, m (sleeve outer diameter)
    sleeve: RigidBody
    sleeve_length: float  # m
    foundation: FoundationSpec | None


@dataclass(frozen=True)
class ActuatorSpec:
    """A horizontal actuator on a bearing's foundation: f_c = gamma u_yf^3 (Eq. 10), sampled and delayed."""

    bearing: int  # 0-based index into RotorLayout.bearings
    gamma: float  # N/m^3 (negative = hardening)
    force_limit_n: float | None  # |f_c| limit of the actuator, N (None: the run's default)
    sample_rate_hz: float | None  # controller sampling rate, Hz (None: the run's default)
    delay_s: float | None  # sensor-to-actuator delay, s (None: the run's default)


@dataclass(frozen=True)
class RotorLayout:
    sections: tuple[ShaftSection, ...]
    disks: tuple[DiskSpec, ...]
    bearings: tuple[BearingSpec, ...]
    actuators: tuple[ActuatorSpec, ...]
    damping_alpha: float = 0.0  # C = alpha M + beta K (shaft; alpha also on the rigid bodies), 1/s
    damping_beta: float = 0.0  # s
    gravity: float = 9.81  # m/s^2 along -z

    @property
    def length(self) -> float:
        return math.fsum(s.length for s in self.sections)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- mass properties ---------------------------------------------------------------------------
def annulus(density: float, outer_d: float, inner_d: float, thickness: float) -> RigidBody:
    """A rigid annular disk (or sleeve) of the given thickness (axial length)."""
    r_o, r_i = outer_d / 2, inner_d / 2
    m = density * math.pi * (r_o**2 - r_i**2) * thickness
    return RigidBody(m, m / 2 * (r_o**2 + r_i**2), m / 12 * (3 * (r_o**2 + r_i**2) + thickness**2))


def sleeve_of_mass(density: float, outer_d: float, inner_d: float, mass: float) -> tuple[RigidBody, float]:
    """An annular sleeve of given mass: its inertias and its length."""
    r_o, r_i = outer_d / 2, inner_d / 2
    length = mass / (density * math.pi * (r_o**2 - r_i**2))
    return RigidBody(mass, mass / 2 * (r_o**2 + r_i**2), mass / 12 * (3 * (r_o**2 + r_i**2) + length**2)), length


def section_at(sections: tuple[ShaftSection, ...], x: float) -> list[ShaftSection]:
    """The section(s) touching axial position x (two at an inner section boundary)."""
    out, x0 = [], 0.0
    tol = 1e-12 * max(1.0, sum(s.length for s in sections))
    for s in sections:
        if x0 - tol <= x <= x0 + s.length + tol:
            out.append(s)
        x0 += s.length
    return out


def legacy_layout(scenario) -> RotorLayout:
    """The paper's rotor (one uniform shaft, one disk, journals at both ends) as a RotorLayout.

    The arithmetic is the one :class:`plant.model.RotorModel` always used, so the numbers are the same.
    """
    sh, dk, jr, br, fd = scenario.shaft, scenario.disk, scenario.journal, scenario.bearing, scenario.foundation
    n_el = scenario.mesh.elements
    mat = Material(sh.youngs_modulus, sh.poisson_ratio, sh.density)
    section = ShaftSection(sh.length, sh.diameter, 0.0, mat, n_el)
    rho = sh.density
    disk = annulus(rho, dk.diameter, sh.diameter, dk.thickness)
    node_x = np.linspace(0.0, sh.length, n_el + 1)
    disk_x = float(node_x[int(round(dk.position * n_el))])
    shaft_m = rho * (math.pi * sh.diameter**2 / 4.0) * sh.length
    journal_m = (jr.rotor_mass - shaft_m - disk.mass) / 2
    if journal_m <= 0:
        raise ScenarioError(
            f"journal.rotor_mass = {jr.rotor_mass!r} kg must exceed shaft + disk mass "
            f"({shaft_m + disk.mass:.4f} kg)"
        )
    sleeve, sleeve_len = sleeve_of_mass(rho, jr.diameter, sh.diameter, journal_m)
    m_f = fd.mass_ratio * jr.rotor_mass
    c_f = fd.damping_ratio * math.sqrt(fd.stiffness * m_f)
    found = FoundationSpec(m_f, fd.stiffness, fd.stiffness, c_f, c_f)
    bearings = tuple(
        BearingSpec(float(x), br.length, br.radial_clearance, br.viscosity, jr.diameter, sleeve, sleeve_len,
                    found)
        for x in (0.0, float(node_x[-1]))
    )
    actuators = tuple(ActuatorSpec(b, scenario.control.gamma, None, None, None) for b in range(2))
    return RotorLayout((section,), (DiskSpec(disk_x, disk),), bearings, actuators,
                       sh.damping_alpha, sh.damping_beta, scenario.environment.gravity)


# ---- the general TOML format -------------------------------------------------------------------
TOP_KEYS = {"name", "materials", "sections", "disks", "bearings", "actuators", "damping", "environment"}
MATERIAL_KEYS = {"youngs_modulus": (1e6, 1e16), "poisson_ratio": (0.0, 0.5), "density": (1.0, 1e5)}
SECTION_KEYS = {"length", "outer_diameter", "inner_diameter", "material", "elements"}
DISK_GEOMETRY = {"outer_diameter", "thickness", "material"}
DISK_MASS = {"mass", "polar_inertia", "diametral_inertia"}
BEARING_KEYS = {"position", "length", "radial_clearance", "viscosity", "journal_diameter",
                "sleeve_length", "sleeve_mass", "sleeve_material", "foundation"}
FOUNDATION_KEYS = {"rigid", "mass", "stiffness", "stiffness_y", "stiffness_z", "damping", "damping_y", "damping_z"}
ACTUATOR_KEYS = {"bearing", "gamma", "force_limit", "sample_rate", "delay"}


def _list_of_tables(data: dict, key: str, *, minimum: int) -> list[dict]:
    items = data.get(key, [])
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise ScenarioError(f"{key} must be an array of tables ([[{key}]])")
    if len(items) < minimum:
        raise ScenarioError(f"{key}: {len(items)} given, at least {minimum} needed")
    return items


def _material(materials: dict[str, Material], key: str, name: Any) -> Material:
    if not isinstance(name, str) or name not in materials:
        raise ScenarioError(f"{key} = {name!r} is not a material defined in [materials] ({sorted(materials)})")
    return materials[name]


def _elements(key: str, value: Any) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise ScenarioError(f"{key} = {value!r} must be an integer")
    if not 1 <= value <= MAX_ELEMENTS:
        raise ScenarioError(f"{key} = {value!r} is outside its allowed range [1, {MAX_ELEMENTS}]")
    return value


def _optional(t: dict, key: str, name: str, lo: float, hi: float, *, open_lo: bool = False) -> float | None:
    if name not in t:
        return None
    return check_number(f"{key}.{name}", t[name], lo, hi, open_lo=open_lo)


def layout_from_dict(data: dict[str, Any]) -> RotorLayout:
    """Validate and resolve the general format (the TOML layout) into a RotorLayout."""
    check_table("", data, TOP_KEYS)
    mats_raw = data.get("materials", {})
    if not isinstance(mats_raw, dict):
        raise ScenarioError("[materials] must be a table of named materials, e.g. [materials.steel]")
    materials: dict[str, Material] = {}
    for name, m in mats_raw.items():
        key = f"materials.{name}"
        check_table(key, m, set(MATERIAL_KEYS), required=set(MATERIAL_KEYS))
        materials[name] = Material(*(check_number(f"{key}.{k}", m[k], *MATERIAL_KEYS[k]) for k in MATERIAL_KEYS))

    sections = []
    for i, t in enumerate(_list_of_tables(data, "sections", minimum=1), 1):
        key = f"sections.{i}"
        check_table(key, t, SECTION_KEYS, required={"length", "outer_diameter", "material"})
        length = check_number(f"{key}.length", t["length"], 0.0, 100.0, open_lo=True)
        d_o = check_number(f"{key}.outer_diameter", t["outer_diameter"], 0.0, 10.0, open_lo=True)
        d_i = check_number(f"{key}.inner_diameter", t.get("inner_diameter", 0.0), 0.0, 10.0)
        if d_i >= d_o:
            raise ScenarioError(f"{key}.inner_diameter = {d_i!r} must be below {key}.outer_diameter = {d_o!r}")
        sections.append(ShaftSection(length, d_o, d_i, _material(materials, f"{key}.material", t["material"]),
                                     _elements(f"{key}.elements", t.get("elements", 1))))
    sections_t = tuple(sections)
    total = math.fsum(s.length for s in sections_t)

    def position(key: str, value: Any) -> float:
        """An axial position on the shaft (within rounding of the sections' summed length)."""
        x = check_number(key, value, 0.0, total * (1 + 1e-12) + 1e-15)
        return min(x, total)

    def local_outer_diameter(x: float) -> tuple[float, Material]:
        touching = section_at(sections_t, x)
        s = max(touching, key=lambda s: s.outer_diameter)
        return s.outer_diameter, s.material

    disks = []
    for i, t in enumerate(_list_of_tables(data, "disks", minimum=0), 1):
        key = f"disks.{i}"
        check_table(key, t, {"position"} | DISK_GEOMETRY | DISK_MASS, required={"position"})
        x = position(f"{key}.position", t["position"])
        given_geometry, given_mass = DISK_GEOMETRY & set(t), DISK_MASS & set(t)
        if given_geometry and given_mass:
            raise ScenarioError(f"{key}: give either geometry {sorted(DISK_GEOMETRY)} or mass properties "
                                f"{sorted(DISK_MASS)}, not both")
        if given_mass:
            if given_mass != DISK_MASS:
                raise ScenarioError(f"{key}: mass properties need all of {sorted(DISK_MASS)}")
            body = RigidBody(check_number(f"{key}.mass", t["mass"], 0.0, 1e6, open_lo=True),
                             check_number(f"{key}.polar_inertia", t["polar_inertia"], 0.0, 1e6),
                             check_number(f"{key}.diametral_inertia", t["diametral_inertia"], 0.0, 1e6))
        else:
            if given_geometry != DISK_GEOMETRY:
                raise ScenarioError(f"{key}: disk geometry needs all of {sorted(DISK_GEOMETRY)} "
                                    f"(or give {sorted(DISK_MASS)})")
            d_shaft, _ = local_outer_diameter(x)
            d_o = check_number(f"{key}.outer_diameter", t["outer_diameter"], 0.0, 20.0, open_lo=True)
            if d_o <= d_shaft:
                raise ScenarioError(f"{key}.outer_diameter = {d_o!r} must exceed the shaft diameter {d_shaft!r} there")
            body = annulus(_material(materials, f"{key}.material", t["material"]).density, d_o, d_shaft,
                           check_number(f"{key}.thickness", t["thickness"], 0.0, 10.0, open_lo=True))
        disks.append(DiskSpec(x, body))

    bearings = []
    raw_bearings = _list_of_tables(data, "bearings", minimum=2)
    if len(raw_bearings) > MAX_BEARINGS:
        raise ScenarioError(f"bearings: {len(raw_bearings)} given, at most {MAX_BEARINGS} allowed")
    for i, t in enumerate(raw_bearings, 1):
        key = f"bearings.{i}"
        check_table(key, t, BEARING_KEYS, required={"position", "length", "radial_clearance", "viscosity",
                                                    "journal_diameter", "foundation"})
        x = position(f"{key}.position", t["position"])
        d_shaft, mat = local_outer_diameter(x)
        d_b = check_number(f"{key}.journal_diameter", t["journal_diameter"], 0.0, 10.0, open_lo=True)
        if d_b <= d_shaft:
            raise ScenarioError(f"{key}.journal_diameter = {d_b!r} must exceed the shaft diameter {d_shaft!r} "
                                "there (the journal is a sleeve on the shaft)")
        if "sleeve_material" in t:
            mat = _material(materials, f"{key}.sleeve_material", t["sleeve_material"])
        if ("sleeve_length" in t) == ("sleeve_mass" in t):
            raise ScenarioError(f"{key}: give exactly one of sleeve_length (m) or sleeve_mass (kg)")
        if "sleeve_mass" in t:
            sleeve, sleeve_len = sleeve_of_mass(
                mat.density, d_b, d_shaft, check_number(f"{key}.sleeve_mass", t["sleeve_mass"], 0.0, 1e6, open_lo=True))
        else:
            sleeve_len = check_number(f"{key}.sleeve_length", t["sleeve_length"], 0.0, 10.0, open_lo=True)
            sleeve = annulus(mat.density, d_b, d_shaft, sleeve_len)
        bearings.append(BearingSpec(
            x, check_number(f"{key}.length", t["length"], 0.0, 10.0, open_lo=True),
            check_number(f"{key}.radial_clearance", t["radial_clearance"], 1e-7, 1e-2),
            check_number(f"{key}.viscosity", t["viscosity"], 0.0, 10.0, open_lo=True),
            d_b, sleeve, sleeve_len, _foundation(f"{key}.foundation", t["foundation"])))
    xs = sorted(b.position for b in bearings)
    if any(b - a <= 1e-9 * total for a, b in zip(xs, xs[1:], strict=False)):
        raise ScenarioError("bearings: two bearings at the same position")

    actuators = []
    seen = set()
    for i, t in enumerate(_list_of_tables(data, "actuators", minimum=0), 1):
        key = f"actuators.{i}"
        check_table(key, t, ACTUATOR_KEYS, required={"bearing"})
        b = t["bearing"]
        if not isinstance(b, int) or isinstance(b, bool) or not 1 <= b <= len(bearings):
            raise ScenarioError(f"{key}.bearing = {b!r} must be a bearing number in [1, {len(bearings)}]")
        if bearings[b - 1].foundation is None:
            raise ScenarioError(f"{key}.bearing = {b}: that bearing sits on rigid ground; an actuator needs a "
                                "foundation mass")
        if b in seen:
            raise ScenarioError(f"{key}.bearing = {b}: that foundation already has an actuator")
        seen.add(b)
        actuators.append(ActuatorSpec(
            b - 1, check_number(f"{key}.gamma", t.get("gamma", 0.0), -1e20, 1e20),
            _optional(t, key, "force_limit", 0.0, 1e9, open_lo=True),
            _optional(t, key, "sample_rate", 0.0, 1e7, open_lo=True),
            _optional(t, key, "delay", 0.0, 10.0)))

    damping = data.get("damping", {})
    check_table("damping", damping, {"alpha", "beta"})
    env = data.get("environment", {})
    check_table("environment", env, {"gravity"})
    return RotorLayout(
        sections_t, tuple(disks), tuple(bearings), tuple(actuators),
        check_number("damping.alpha", damping.get("alpha", 0.0), 0.0, 1e4),
        check_number("damping.beta", damping.get("beta", 0.0), 0.0, 1e-2),
        check_number("environment.gravity", env.get("gravity", 9.81), 0.0, 1e3),
    )


def _foundation(key: str, t: Any) -> FoundationSpec | None:
    if not isinstance(t, dict):
        raise ScenarioError(f"{key} must be a table ([bearings.foundation]): rigid = true, or mass and springs")
    check_table(key, t, FOUNDATION_KEYS)
    if t.get("rigid", False) is True:
        if set(t) != {"rigid"}:
            raise ScenarioError(f"{key}: rigid = true takes no other keys (got {sorted(set(t) - {'rigid'})})")
        return None
    if "rigid" in t and t["rigid"] is not False:
        raise ScenarioError(f"{key}.rigid = {t['rigid']!r} must be true or false")
    if "mass" not in t:
        raise ScenarioError(f"{key}: give mass (kg) and stiffness (N/m), or rigid = true")

    def pair(name: str, lo: float, hi: float) -> tuple[float, float]:
        both = t.get(name)
        out = []
        for axis in "yz":
            k = f"{name}_{axis}"
            if k in t and both is not None:
                raise ScenarioError(f"{key}: give {name} or {k}, not both")
            v = t.get(k, both)
            if v is None:
                raise ScenarioError(f"{key}: {name} (or {name}_y and {name}_z) is required")
            out.append(check_number(f"{key}.{k if k in t else name}", v, lo, hi))
        return out[0], out[1]

    ky, kz = pair("stiffness", 1.0, 1e14)
    if "damping" not in t and "damping_y" not in t and "damping_z" not in t:
        cy = cz = 0.0
    else:
        cy, cz = pair("damping", 0.0, 1e9)
    return FoundationSpec(check_number(f"{key}.mass", t["mass"], 0.0, 1e6, open_lo=True), ky, kz, cy, cz)
