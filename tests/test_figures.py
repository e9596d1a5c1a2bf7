"""Figures: every figure command writes its PNGs with a title naming the case and labelled axes (read back from
the Figure objects written), and the numerics behind them (mode tracking, envelopes) hold against oracles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _figure_checks import assert_figure

from reports.case import case_label


def test_case_label_names_length_speed_and_gamma():
    """Oracle: hand-written strings for one case (SI in, mm and rpm out)."""
    w = 2512.941 * np.pi / 30
    s = case_label(bearing_length_m=0.0175, speed_rad_s=w + 5 * np.pi / 30, omega_w_rad_s=w, gamma=-8e13)
    assert s == "L_b = 17.5 mm, 2517.9 rpm (ω_w +5.0 rpm), γ = −8e13 N/m³"
    assert case_label(bearing_length_m=float("nan"), gamma=0.0) == "γ = 0 N/m³"


def test_track_modes_follows_a_crossing_that_sorting_swaps():
    """Oracle: a constructed pair of modes with fixed orthogonal shapes whose frequencies cross at s = 0.5.

    Tracking by MAC keeps each mode in its column (straight lines); sorting by frequency would swap them.
    """
    from plant.stability import track_modes

    s = np.linspace(0, 1, 11)
    e = np.eye(3, dtype=complex)
    vals, shapes = [], []
    for x in s:
        lam = np.array([-1 + 1j * (10 + 10 * x), -2 + 1j * (20 - 10 * x), -3 + 1j * 40])
        order = np.random.default_rng(int(10 * x)).permutation(3)  # candidates come in any order
        vals.append(lam[order])
        shapes.append(e[:, order] * np.exp(1j * x))  # an arbitrary complex scaling does not change MAC
    lam, _ = track_modes(vals, shapes, n_modes=2)
    np.testing.assert_allclose(lam[:, 0].imag, 10 + 10 * s)
    np.testing.assert_allclose(lam[:, 1].imag, 20 - 10 * s)
    sorted_low = np.sort(np.array([v.imag for v in vals]), axis=1)[:, 0]
    assert not np.allclose(sorted_low, lam[:, 0].imag)  # sorting would have swapped at the crossing


@pytest.fixture(scope="module")
def onset(default_model):
    from plant.linear import instability_speed
    from plant.stability import campbell

    inst = instability_speed(default_model)
    w = inst.speed_rad_s
    return default_model, inst, campbell(default_model, np.linspace(0.9 * w, 1.1 * w, 8), n_modes=6)


def test_campbell_tracks_the_critical_mode_through_omega_w(onset):
    """Oracles: Brent's omega_w and its whirl frequency (plant.linear), and the state matrix's own eigenvalues.

    The tracked critical mode changes the sign of its real part exactly between the grid speeds around omega_w,
    its frequency there is the onset's whirl frequency, and every tracked value is an eigenvalue at its speed.
    """
    import scipy.linalg as la

    from plant.equilibrium import solve_equilibrium
    from plant.linear import state_matrix

    model, inst, data = onset
    w = inst.speed_rad_s
    k = data.critical_mode(w)
    re = data.eigenvalues[:, k].real
    below = data.speeds_rad_s < w
    assert np.all(re[below] < 0) and np.all(re[~below] > 0)
    f = np.interp(w, data.speeds_rad_s, data.eigenvalues[:, k].imag / (2 * np.pi))
    assert f == pytest.approx(inst.whirl_frequency_hz, abs=0.05)
    assert data.continuity.min() > 0.9
    i = len(data.speeds_rad_s) - 1
    exact = la.eigvals(state_matrix(model, solve_equilibrium(model, float(data.speeds_rad_s[i]))))
    for lam in data.eigenvalues[i]:
        assert np.min(np.abs(exact - lam)) < 1e-6 * abs(lam)
    assert data.bearing_length_m == model.bearing.length


def test_campbell_and_stability_map_figures(onset, tmp_path):
    """Oracle: the Figures written, read back: case in the title, labelled axes, omega_w marked with its value."""
    from reports.stability_plots import plot_campbell, plot_stability_map

    model, inst, data = onset
    w = inst.speed_rad_s
    keep: list = []
    p1 = plot_campbell(data, w, tmp_path / "campbell.png", keep=keep)
    p2 = plot_stability_map(data, w, tmp_path / "stability_map.png", keep=keep)
    campbell_fig, map_fig = keep
    assert_figure(campbell_fig, p1, "Campbell diagram", "L_b = 20 mm", "γ = 0")
    assert_figure(map_fig, p2, "Stability map", "L_b = 20 mm")
    zoom = campbell_fig.axes[1]
    assert zoom.get_ylim()[1] < 3 * inst.whirl_frequency_hz  # the zoom shows the ~21 Hz crossing large
    texts = [t.get_text() for ax in map_fig.axes for t in ax.texts]
    assert any(f"ω_w = {inst.speed_rpm:.1f} rpm" in t for t in texts)
    labels = [t.get_text() for leg in map_fig.legends for t in leg.get_texts()]
    assert sum("critical mode" in x for x in labels) == 1


def test_envelope_keeps_every_sample_inside_its_window():
    """Oracle: brute force per window on an uneven time grid (what an implicit integrator returns);
    a partial last window (here 0.3 of a period) joins the window before it, so the band does not
    dip at the end, and still holds every sample."""
    from reports.envelope import envelope

    for span in (5.0, 5.0 + 0.3 / 7):
        t = np.sort(np.random.default_rng(1).uniform(0, span, 4000))
        y = np.sin(2 * np.pi * 7 * t) * np.exp(0.2 * t)
        tm, lo, hi = envelope(t, y, 1 / 7)
        edges = t[0] + np.arange(len(tm) + 1) / 7
        assert len(tm) == int((t[-1] - t[0]) * 7 + 0.1)  # whole periods only
        for j in range(len(tm)):
            sel = (t >= edges[j]) & (t < edges[j + 1]) if j < len(tm) - 1 else t >= edges[j]
            assert lo[j] == y[sel].min() and hi[j] == y[sel].max()


def _cycle(clearance, amp=0.03, centre=(0.13, -0.02), f_hz=20.9, stable=True):
    from plant.rotor_cmr import PredictedCycle

    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    orbit = np.array([centre[0] + amp * np.cos(th), centre[1] + amp * np.sin(th)]) * clearance
    journal = np.stack([orbit, orbit])
    zero = np.zeros_like(journal)
    return PredictedCycle(263.7, -8e13, amp, stable, f_hz, th, True, journal, zero, zero, zero, clearance,
                          np.array([centre, centre]) * clearance)


def _record(clearance, seconds=2.0, rate=5000.0, f_hz=20.9, amp=0.03, centre=(0.13, -0.02), force=0.03,
            window=None):
    """A synthetic run's figure data, through the run's own digest (``window``: its ring, default all)."""
    from cosim.run.digest import WINDOW_SAMPLES, RunDigest

    n = int(seconds * rate)
    d = RunDigest(2, np.zeros((2, 2)), [clearance] * 2, window=window or WINDOW_SAMPLES)
    for k in range(n):
        ph = 2 * np.pi * f_hz * k / rate
        r = np.array([centre[0] + amp * np.cos(ph), centre[1] + amp * np.sin(ph)]) * clearance
        f = force * np.cos(ph) ** 3
        d.add(k / rate, np.stack([r, r]), (f, f), (False, False), False, 1e-4, 1e-5, 5e-5, 1e-5)
    return d.finish().figure_data()


def test_run_figures_zoom_on_the_orbit(tmp_path):
    """Oracle: a synthetic run (a 0.03 c_r circular orbit) and reference: the zoom frames the orbit, the
    context panel the whole clearance; titles carry the case."""
    from cosim.run.reference import Reference
    from reports.run_plots import plot_run

    c = 90e-6
    case = case_label(bearing_length_m=0.02, speed_rad_s=263.7, omega_w_rad_s=263.15, gamma=-8e13)
    keep: list = []
    paths = plot_run(_record(c), Reference(_cycle(c), [], 11), c, tmp_path / "run", case=case, keep=keep)
    assert [Path(p).name for p in paths] == ["run-time.png", "run-orbit.png", "run-force.png", "run-bearings.png"]
    assert len([a for a in keep[3].axes if a.get_visible()]) == 2  # one orbit panel per bearing
    for fig, p in zip(keep, paths, strict=True):
        assert_figure(fig, p, "L_b = 20 mm", "γ = −8e13 N/m³", "ω_w +5.3 rpm")
    context, zoom = keep[1].axes
    assert context.get_xlim()[1] >= 1.0 and zoom.get_xlim()[1] - zoom.get_xlim()[0] < 0.1
    lo, hi = zoom.get_xlim()
    assert lo < 0.13 - 0.03 and hi > 0.13 + 0.03
    # uncontrolled: no reference cycle and no force; the figure says so instead of a bare flat line
    keep = []
    plot_run(_record(c, force=0.0), Reference(None, [], 11), c, tmp_path / "u", case=case, keep=keep)
    assert any("no control force" in t.get_text() for t in keep[2].axes[0].texts)
    # a run longer than the digest's ring: envelope bins and the last samples, the same four figures
    keep = []
    long = _record(c, seconds=8.0, window=4096)
    assert not long.whole and len(long.tail_t) == 4096
    paths = plot_run(long, Reference(_cycle(c), [], 11), c, tmp_path / "long", case=case, keep=keep)
    assert len(paths) == 4
    ax = keep[0].axes[0]
    assert ax.get_xlim() == pytest.approx((0.0, 8.0 - 1 / 5000.0))
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.max() == pytest.approx(np.hypot(0.13, -0.02) + 0.03, rel=1e-3)  # the orbit's farthest point
    assert "last 0.819 s" in keep[1].legends[0].texts[0].get_text() or any(
        "last 0.819 s" in t.get_text() for lg in keep[1].legends for t in lg.texts)


def test_transient_figure(default_model, tmp_path):
    """Oracle: a short real transient; the figure names the speed offset and gamma it ran with."""
    from plant.linear import instability_speed
    from plant.transient import simulate_transient, start_state
    from reports.transient_plots import plot_transient

    w = instability_speed(default_model).speed_rad_s
    speed = w + 5 * np.pi / 30
    w0, eq = start_state(default_model, speed, "perturbed", 0.03)
    tr = simulate_transient(default_model, speed, w0, 0.05)
    keep: list = []
    p = plot_transient(default_model, tr, eq, tmp_path / "transient.png", gamma=0.0, omega_w_rad_s=w, keep=keep)
    assert_figure(keep[0], p, "Transient", "L_b = 20 mm", "ω_w +5.0 rpm", "γ = 0 N/m³")


def _rows():
    rows = []
    for f in (0.01, 1.0):
        for d in (0, 10):
            for g in (-2e13, -8e13, -2e14):
                whip = f == 0.01 or d == 10 and g == -2e14
                rows.append({"gamma": g, "force_limit": f, "sample_rate": 5000, "delay_samples": d,
                             "speed_offset_rpm": 3.0, "amplitude_rms_bearing1": 0.03 + 1e-16 * abs(g) * (d + 1),
                             "growth_rate_per_s": 0.05 if whip else -0.001 * d, "outcome": "whip" if whip else "whirl",
                             "control_force_peak_n": min(f, 1e-15 * abs(g))})
    rows.append({"gamma": -8e13, "force_limit": 1.0, "delay_samples": 5, "outcome": "error", "error": "x"})
    return rows


def test_sweep_figures_group_points_and_tell_outcomes_apart(tmp_path):
    """Oracle: a hand-made 2 x 2 x 3 grid. Each line joins points that share every other axis, in increasing
    order (no zig-zag); whirl and whip have their own markers; the log axis labels the swept values."""
    from reports.sweep_plots import plot_sweep

    keep: list = []
    paths = plot_sweep(_rows(), 0.05, tmp_path, keep=keep)
    assert [Path(p).name for p in paths] == ["amplitude_vs_gamma.png", "force_vs_target.png", "margin_vs_delay.png"]
    for fig, p in zip(keep, paths, strict=True):
        assert_figure(fig, p, "Sweep")
    ax = keep[0].axes[0]
    joined = [ln for ln in ax.lines if ln.get_linestyle() == "-" and not ln.get_label().startswith("_")]
    assert len(joined) == 4  # (force limit, delay) groups
    for ln in joined:
        x = ln.get_xdata()
        assert len(x) == 3 and (np.all(np.diff(x) > 0) or np.all(np.diff(x) < 0))
    markers = {ln.get_marker() for ln in ax.lines if ln.get_linestyle() == "None"}
    assert {"o", "^"} <= markers
    ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert ticks == ["2e+13", "8e+13", "2e+14"]
    assert "1 failed point not shown" in ax.get_title()
    delay_ax = keep[2].axes[0]
    joined = [ln for ln in delay_ax.lines if ln.get_linestyle() == "-" and not ln.get_label().startswith("_")]
    assert len(joined) == 6  # (force limit, gamma) groups


def test_paper_transient_figure_draws_envelopes(tmp_path):
    """Oracle: synthetic traces of 62 periods: each is drawn as one band point per window, not as 15,000 strokes,
    and the title names Fig. 5's case."""
    from matplotlib.collections import PolyCollection

    from reports.paper import draw_transient_figure

    t = np.linspace(0, 3, 15000)  # 62 periods: still a band (a run cut short by contact may be far shorter)
    traces = [(a, t, 0.2 + a * np.exp(0.05 * t) * np.sin(2 * np.pi * 20.8 * t)) for a in (0.04, 0.07)]
    keep: list = []
    p = draw_transient_figure(5, 17.5, [(-5.0, traces, 1.25 / 20.8), (5.0, traces, 1.25 / 20.8)],
                              tmp_path / "fig5.png", keep=keep)
    assert_figure(keep[0], p, "Fig. 5", "L_b = 17.5 mm", "dΩ = +5 rpm")
    right = keep[0].axes[1]
    bands = [c for c in right.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 1 and len(bands[0].get_paths()[0].vertices) < 400
    assert all(len(ln.get_xdata()) < 200 for ln in right.lines if ln.get_linestyle() == "--")


def test_paper_cycle_figures_7_and_8(tmp_path):
    """Oracle: the cubic law on the figure's own data. The drawn control force is γ·u_yf³ of the drawn
    foundation displacement, and the stronger gain gives the smaller cycle; titles and units checked."""
    from plant.scenario import load_scenario
    from reports.paper import figs78

    keep: list = []
    report: dict = {}
    figs78(load_scenario(), tmp_path, report, keep=keep)
    assert_figure(keep[0], tmp_path / "fig7_forces.png", "Fig. 7", "L_b = 17.5 mm", "ω_w +5 rpm")
    assert_figure(keep[1], tmp_path / "fig8_displacements.png", "Fig. 8", "L_b = 17.5 mm")
    (force_ax, _), (disp_ax, _) = keep[0].axes[:2], keep[1].axes[:2]
    for g, f_line, u_line in zip((-8e12, -8e13), force_ax.lines, disp_ax.lines, strict=True):
        u = np.asarray(u_line.get_ydata()) * 1e-6
        np.testing.assert_allclose(f_line.get_ydata(), g * u**3, rtol=1e-9, atol=1e-12)
        assert "N/m³" in f_line.get_label()
    r = report["figs78"]
    assert r["-8e+13"]["amplitude_rms_bearing1"] < r["-8e+12"]["amplitude_rms_bearing1"]


@pytest.mark.slow
def test_paper_figures_3_and_6(tmp_path):
    """Oracle: the paper's qualitative results on the drawn data (17.5 mm whirl with a fold of cycles,
    20 mm whip made whirl by γ = −8e13 N/m³); titles and units checked."""
    from plant.scenario import load_scenario
    from reports.paper import fig3, fig6

    keep: list = []
    report: dict = {}
    fig3(load_scenario(), tmp_path, report, 12, keep=keep)
    fig6(load_scenario(), tmp_path, report, keep=keep)
    assert_figure(keep[0], tmp_path / "fig3_cmr_vs_continuation.png", "Fig. 3", "L_b = 17.5 mm", "L_b = 20 mm")
    assert_figure(keep[1], tmp_path / "fig6_control.png", "Fig. 6", "L_b = 20 mm")
    assert report["fig3"]["17.5"]["classification"] == "supercritical"
    assert report["fig3"]["20.0"]["classification"] == "subcritical"
    assert report["fig6"]["20.0"]["-8e+13"]["classification"] == "supercritical"
