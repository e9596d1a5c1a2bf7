"""The general scenario format and the general model: the paper's rotor as one instance, stepped and
hollow shafts against closed forms, and a rotor on linearized bearings against an assembly written here."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as la
from scipy.optimize import brentq

from plant.bearing import ShortBearing, film_force_jacobian
from plant.equilibrium import solve_equilibrium
from plant.fem import BeamSection, assemble_shaft, timoshenko_element
from plant.linear import eigenvalues
from plant.model import build_model
from plant.scenario import ScenarioError, apply_overrides, load_scenario, scenario_from_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RIGID_MIDDLE = Path(__file__).resolve().parent / "data" / "three_bearings_rigid_middle.toml"
STEEL = dict(youngs_modulus=210e9, poisson_ratio=0.3, density=7800.0)


def general(path: str | Path) -> dict:
    with open(EXAMPLES / path, "rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def paper_general():
    return load_scenario(EXAMPLES / "paper_rotor.toml")


# ---- the paper's rotor is one instance of the general format ----------------------------------
def test_paper_rotor_in_general_format_is_the_same_model(default_model, paper_general):
    """Oracle: today's default scenario (paper Table 1): the same matrices, loads and maps, bit for bit."""
    m = build_model(paper_general)
    d = default_model
    for name in ("M", "K", "C", "G"):
        a, b = getattr(d, name), getattr(m, name)
        assert (a != b).nnz == 0, name
    assert np.array_equal(d.f_gravity, m.f_gravity) and np.array_equal(d.node_x, m.node_x)
    assert np.array_equal(d.journal_dofs, m.journal_dofs) and np.array_equal(d.foundation_dofs, m.foundation_dofs)
    assert d.bearings == m.bearings and d.masses.rotor_kg == m.masses.rotor_kg
    rng = np.random.default_rng(3)
    eq = solve_equilibrium(d, 250.0)
    w = eq.state[:, None] + 1e-6 * rng.standard_normal((d.n_state, 2))
    assert np.array_equal(d.rhs(w, 250.0), m.rhs(w, 250.0))
    assert np.array_equal(eq.x, solve_equilibrium(m, 250.0).x)


@pytest.mark.slow
def test_paper_rotor_in_general_format_gives_todays_numbers(model_for):
    """Oracle: today's default scenario: omega_w, c1 and the fold of cycles at L_b = 17.5 mm to 1e-10."""
    from plant.fold import locate_fold
    from plant.linear import instability_speed
    from plant.rotor_cmr import reduce_rotor

    sc = apply_overrides(load_scenario(EXAMPLES / "paper_rotor.toml"),
                         ["bearings.1.length=0.0175", "bearings.2.length=0.0175"])
    out = []
    for m in (model_for("bearing.length=0.0175"), build_model(sc)):
        w = instability_speed(m).speed_rad_s
        red = reduce_rotor(m, w, order=5)
        fold = locate_fold(m, w, red, order=5, gamma=0.0)
        out.append((w, red.normal_form()["c1"], fold["speed_rad_s"], fold["amplitude_rms_bearing1"]))
    np.testing.assert_allclose(out[1], out[0], rtol=1e-10)


# ---- the format -------------------------------------------------------------------------------
@pytest.mark.parametrize("edit, message", [
    (lambda d: d["bearings"].pop(), "bearings: 1 given, at least 2 needed"),
    (lambda d: d["bearings"][0].update(viscosity=-1.0), "bearings.1.viscosity = -1.0 is outside its allowed range"),
    (lambda d: d["bearings"][1].update(position=0.7), "bearings.2.position = 0.7 is outside its allowed range"),
    (lambda d: d["bearings"][0].update(lenght=0.02), "unknown key(s) ['bearings.1.lenght']"),
    (lambda d: d["bearings"][0].update(journal_diameter=0.01), "must exceed the shaft diameter"),
    (lambda d: d["sections"][0].update(inner_diameter=0.02), "must be below sections.1.outer_diameter"),
    (lambda d: d["sections"][0].update(material="brass"), "sections.1.material = 'brass' is not a material"),
    (lambda d: d["disks"][0].update(mass=1.0), "give either geometry"),
    (lambda d: d["bearings"][0]["foundation"].update(stiffness_y=1e5), "give stiffness or stiffness_y, not both"),
    (lambda d: d["actuators"][0].update(bearing=3), "actuators.1.bearing = 3 must be a bearing number in [1, 2]"),
    (lambda d: d["actuators"][1].update(bearing=1), "that foundation already has an actuator"),
    (lambda d: d["bearings"][0].update(sleeve_length=0.02), "give exactly one of sleeve_length"),
    (lambda d: d["bearings"][0].update(foundation={"rigid": True, "mass": 1.0}), "rigid = true takes no other keys"),
])
def test_bad_general_scenarios_name_the_key(edit, message):
    """Oracle: the validation contract: one line naming the key (1-based item) and the allowed range."""
    d = copy.deepcopy(general("paper_rotor.toml"))
    edit(d)
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        scenario_from_dict(d)


def test_rigid_ground_refuses_an_actuator():
    """Oracle: the format's rule: an actuator needs a foundation mass."""
    d = general(RIGID_MIDDLE)
    d["actuators"][0]["bearing"] = 2
    with pytest.raises(ScenarioError, match="sits on rigid ground"):
        scenario_from_dict(d)


def test_general_overrides_and_round_trip(paper_general):
    """Oracle: --set paths into list items (1-based) land in the model; control.gamma sets every actuator."""
    sc = apply_overrides(paper_general, ["bearings.2.viscosity=0.03", "control.gamma=-1e12",
                                         "bearings.1.foundation.stiffness=2e5"])
    m = build_model(sc)
    assert m.bearings[1].viscosity == 0.03 and m.bearings[0].viscosity == 0.028
    assert np.all(m.actuator_gamma == -1e12) and m.gamma == -1e12
    assert m.K[m.foundation_dofs[0, 0], m.foundation_dofs[0, 0]] == 2e5
    assert scenario_from_dict(sc.to_dict()) == sc
    for bad, msg in (("bearings.3.viscosity=1", r"needs an item number in \[1, 2\]"),
                     ("bearings.1.foundation=1", "cannot replace a whole table"),
                     ("bearings.1.colour=1", "unknown key")):
        with pytest.raises(ScenarioError, match=msg):
            apply_overrides(paper_general, [bad])


def test_layout_features_become_nodes():
    """Oracle: the layout: disks and bearings off the section grid get their own node; DOF counts."""
    m = build_model(load_scenario(RIGID_MIDDLE))
    assert m.n_bearings == 3 and list(m.grounded) == [False, True, False]
    assert m.n_dof == 4 * m.n_nodes + 4  # two foundation masses, the middle bearing on rigid ground
    for x, node in [(0.15, m.disk_nodes[0]), (0.75, m.disk_nodes[1]), (0.45, m.bearing_nodes[1])]:
        assert abs(m.node_x[node] - x) < 1e-12
    assert m.actuator_bearings == (0, 2)
    assert list(m.foundation_dofs[1]) == [-1, -1]


# ---- FE against closed forms for stepped and hollow shafts ------------------------------------
def stepped_free_free_exact(segments, n_modes):
    """Euler-Bernoulli free-free stepped beam by transfer matrices of [w, w', EI w'', EI w'''] (exact)."""
    def det(omega):
        T = np.eye(4)
        for L, EI, rhoA in segments:
            b = (rhoA * omega**2 / EI) ** 0.25
            x = b * L
            c0 = (np.cosh(x) + np.cos(x)) / 2
            c1 = (np.sinh(x) + np.sin(x)) / (2 * b)
            c2 = (np.cosh(x) - np.cos(x)) / (2 * b**2)
            c3 = (np.sinh(x) - np.sin(x)) / (2 * b**3)
            b4 = b**4
            Ts = np.array([
                [c0, c1, c2 / EI, c3 / EI],
                [b4 * c3, c0, c1 / EI, c2 / EI],
                [EI * b4 * c2, EI * b4 * c3, c0, c1],
                [EI * b4 * c1, EI * b4 * c2, b4 * c3, c0],
            ])
            T = Ts @ T
        sub = T[2:, :2]  # free ends: EI w'' = EI w''' = 0 at both ends
        scale = np.abs(sub).max()
        return (sub[0, 0] * sub[1, 1] - sub[0, 1] * sub[1, 0]) / scale**2

    grid = np.geomspace(1.0, 2e4, 6000)
    vals = np.array([det(w) for w in grid])
    roots = [brentq(det, grid[i], grid[i + 1], xtol=1e-12) for i in np.flatnonzero(np.sign(vals[:-1]) !=
                                                                                      np.sign(vals[1:]))]
    return np.array(roots[:n_modes])


def plane_frequencies(sections, node_x):
    M, K, _ = assemble_shaft(sections, node_x)
    dofs = np.sort(np.concatenate([4 * np.arange(len(node_x)), 4 * np.arange(len(node_x)) + 3]))
    w2 = la.eigh(K.toarray()[np.ix_(dofs, dofs)], M.toarray()[np.ix_(dofs, dofs)], eigvals_only=True)
    return np.sqrt(np.clip(w2, 0, None))


def test_stepped_hollow_free_free_beam_matches_transfer_matrix():
    """Oracle: exact Euler-Bernoulli transfer-matrix frequencies of a slender free-free stepped beam with
    a hollow middle step. At L/d >= 50 the FE's shear and rotary inertia lower the first four modes by
    less than 5e-4 (they can only lower them)."""
    parts = [(0.8, BeamSection(0.008, **STEEL)), (0.6, BeamSection(0.012, **STEEL, inner_diameter=0.008)),
             (0.6, BeamSection(0.006, **STEEL))]
    node_x, sections, x0 = [0.0], [], 0.0
    for L, sec in parts:
        node_x += list(x0 + np.linspace(0, L, 31)[1:])
        sections += [sec] * 30
        x0 += L
    w = plane_frequencies(sections, np.array(node_x))
    assert np.sum(w < 1.0) == 2  # two rigid-body modes
    exact = stepped_free_free_exact([(L, s.youngs_modulus * s.second_moment, s.density * s.area)
                                     for L, s in parts], 4)
    flex = w[w > 1.0][:4]
    np.testing.assert_allclose(flex, exact, rtol=5e-4)
    assert np.all(flex < exact)


def test_hollow_stubby_beam_matches_timoshenko_closed_form():
    """Oracle: exact Timoshenko simply-supported frequencies of a hollow stubby beam (L/d = 4), and
    Cowper's thin-tube limit kappa -> 2(1+nu)/(4+3nu)."""
    sec = BeamSection(0.05, **STEEL, inner_diameter=0.03)
    L = 0.2
    k_n = np.pi / L
    E, I, A, rho = sec.youngs_modulus, sec.second_moment, sec.area, sec.density
    assert np.isclose(I, np.pi * (0.05**4 - 0.03**4) / 64, rtol=1e-15)
    kGA = sec.shear_coefficient * sec.shear_modulus * A
    a = rho * A * rho * I
    b = -(rho * A * (E * I * k_n**2 + kGA) + rho * I * kGA * k_n**2)
    c = kGA * k_n**2 * (E * I * k_n**2 + kGA) - (kGA * k_n) ** 2
    exact = np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a))
    x = np.linspace(0, L, 161)
    M, K, _ = assemble_shaft(sec, x)
    dofs = np.sort(np.concatenate([4 * np.arange(161), 4 * np.arange(161) + 3]))
    dofs = dofs[(dofs != 0) & (dofs != 4 * 160)]
    w2 = la.eigh(K.toarray()[np.ix_(dofs, dofs)], M.toarray()[np.ix_(dofs, dofs)], eigvals_only=True)
    assert np.isclose(np.sqrt(w2[0]), exact, rtol=2e-4)
    thin = BeamSection(0.05, **STEEL, inner_diameter=0.05 * (1 - 1e-9))
    nu = 0.3
    assert np.isclose(thin.shear_coefficient, 2 * (1 + nu) / (4 + 3 * nu), rtol=1e-8)


# ---- a rotor on linearized bearings against an assembly written here --------------------------
LAYOUT = {
    "name": "assembly-check",
    "materials": {"steel": STEEL, "alu": {"youngs_modulus": 70e9, "poisson_ratio": 0.33, "density": 2700.0}},
    "sections": [
        {"length": 0.3, "outer_diameter": 0.014, "material": "steel", "elements": 3},
        {"length": 0.2, "outer_diameter": 0.02, "inner_diameter": 0.01, "material": "alu", "elements": 2},
    ],
    "disks": [{"position": 0.25, "outer_diameter": 0.09, "thickness": 0.015, "material": "steel"},
              {"position": 0.42, "mass": 0.6, "polar_inertia": 4e-4, "diametral_inertia": 2.5e-4}],
    "bearings": [
        {"position": 0.05, "length": 0.02, "radial_clearance": 9e-5, "viscosity": 0.028, "journal_diameter": 0.031,
         "sleeve_length": 0.02, "foundation": {"mass": 0.3, "stiffness_y": 1e5, "stiffness_z": 3e5,
                                               "damping_y": 10.0, "damping_z": 25.0}},
        {"position": 0.3, "length": 0.015, "radial_clearance": 7e-5, "viscosity": 0.02, "journal_diameter": 0.03,
         "sleeve_mass": 0.05, "foundation": {"rigid": True}},
        {"position": 0.5, "length": 0.02, "radial_clearance": 9e-5, "viscosity": 0.028, "journal_diameter": 0.031,
         "sleeve_length": 0.02, "foundation": {"mass": 0.4, "stiffness": 2e5, "damping": 30.0}},
    ],
    "actuators": [{"bearing": 3, "gamma": -1e12}],
}


def independent_assembly(speed, r, v):
    """Dense M, D, K of LAYOUT written out by hand: nodes, elements, bodies, foundations, bearing tangents."""
    steel = BeamSection(0.014, 210e9, 0.3, 7800.0)
    alu = BeamSection(0.02, 70e9, 0.33, 2700.0, inner_diameter=0.01)
    x = np.array([0.0, 0.05, 0.1, 0.2, 0.25, 0.3, 0.4, 0.42, 0.5])  # grid 0.1 + features 0.05, 0.25, 0.42
    secs = [steel] * 5 + [alu] * 3
    nn = len(x)
    n = 4 * nn + 4  # foundations of bearings 1 and 3 at the end
    M, K, G, C = (np.zeros((n, n)) for _ in range(4))
    for e in range(nn - 1):
        m_e, k_e, g_e = timoshenko_element(secs[e], x[e + 1] - x[e])
        idx = slice(4 * e, 4 * e + 8)
        M[idx, idx] += m_e
        K[idx, idx] += k_e
        G[idx, idx] += g_e

    def body(node, m, ip, i_d):
        i = 4 * node
        M[i, i] += m
        M[i + 1, i + 1] += m
        M[i + 2, i + 2] += i_d
        M[i + 3, i + 3] += i_d
        G[i + 2, i + 3] += ip
        G[i + 3, i + 2] -= ip

    def annulus(rho, d_o, d_i, t):
        m = rho * np.pi * (d_o**2 - d_i**2) / 4 * t
        return m, m / 8 * (d_o**2 + d_i**2), m / 12 * (3 * (d_o**2 + d_i**2) / 4 + t**2)

    body(4, *annulus(7800.0, 0.09, 0.014, 0.015))
    body(7, 0.6, 4e-4, 2.5e-4)
    body(1, *annulus(7800.0, 0.031, 0.014, 0.02))
    # bearing 2 sits at the step (x = 0.3): the sleeve bore is the larger shaft there
    m2 = 0.05
    l2 = m2 / (2700.0 * np.pi * (0.03**2 - 0.02**2) / 4)
    body(5, m2, m2 / 8 * (0.03**2 + 0.02**2), m2 / 12 * (3 * (0.03**2 + 0.02**2) / 4 + l2**2))
    body(8, *annulus(2700.0, 0.031, 0.02, 0.02))
    f1, f3 = 4 * nn, 4 * nn + 2
    for f, m, ky, kz, cy, cz in ((f1, 0.3, 1e5, 3e5, 10.0, 25.0), (f3, 0.4, 2e5, 2e5, 30.0, 30.0)):
        M[f, f] = M[f + 1, f + 1] = m
        K[f, f], K[f + 1, f + 1], C[f, f], C[f + 1, f + 1] = ky, kz, cy, cz
    D = C + speed * G
    bearings = [(1, f1, ShortBearing(0.0155, 0.02, 9e-5, 0.028)), (5, None, ShortBearing(0.015, 0.015, 7e-5, 0.02)),
                (8, f3, ShortBearing(0.0155, 0.02, 9e-5, 0.028))]
    for b, (node, f, brg) in enumerate(bearings):
        _, _, jac = film_force_jacobian(brg, r[b, 0], r[b, 1], v[b, 0], v[b, 1], speed)
        # film force +F on the journal, -F on the foundation; moved to the left side: K += -dF/dr
        ends = [(4 * node, 1.0)] + ([(f, -1.0)] if f is not None else [])
        for i0, si in ends:
            for j0, sj in ends:
                K[i0 : i0 + 2, j0 : j0 + 2] -= si * sj * jac[:, :2]
                D[i0 : i0 + 2, j0 : j0 + 2] -= si * sj * jac[:, 2:]
    return M, D, K, f3


def test_linearized_rotor_matches_independent_assembly():
    """Oracle: eigenvalues of a hand assembly of the same layout (explicit nodes, element and body
    matrices, anisotropic foundations, rigid ground, the bearing tangents, the actuator's tangent)."""
    sc = scenario_from_dict(LAYOUT)
    m = build_model(sc)
    assert m.n_nodes == 9
    speed = 300.0
    eq = solve_equilibrium(m, speed)
    r = m.relative(eq.x)
    M, D, K, f3 = independent_assembly(speed, r, np.zeros_like(r))
    K[f3, f3] += -3 * -1e12 * eq.x[f3] ** 2
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-la.solve(M, K), -la.solve(M, D)]])
    ref = np.sort_complex(la.eigvals(A))
    got = np.sort_complex(eigenvalues(m, eq))
    scale = np.abs(ref)
    low = scale < 1e4  # the modes that matter; the stiff ones agree to rounding of their size
    np.testing.assert_allclose(got[low], ref[low], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6 * scale.max())
