"""PNG figures of the actuator design chart: the (key, gamma) map and the Hopf curve."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.design import DesignMap
from plant.sampled_control import SampledActuator
from plant.units import RPM_PER_RAD_S
from reports._pyplot import pyplot as _pyplot

# display unit and factor from SI for the keys a designer varies most; others are shown in SI
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "bearing.length": ("mm", 1e3), "bearing.radial_clearance": ("um", 1e6), "bearing.viscosity": ("Pa s", 1.0),
    "journal.diameter": ("mm", 1e3), "shaft.diameter": ("mm", 1e3), "shaft.length": ("mm", 1e3),
    "disk.diameter": ("mm", 1e3), "disk.thickness": ("mm", 1e3), "foundation.stiffness": ("N/m", 1.0),
    "foundation.mass_ratio": ("-", 1.0), "foundation.damping_ratio": ("-", 1.0), "journal.rotor_mass": ("kg", 1.0),
}
GAMMA_SCALE = 1e13


def key_axis(key: str) -> tuple[str, float]:
    unit, f = DISPLAY_UNITS.get(key, ("SI", 1.0))
    return f"{key} ({unit})", f


def _actuator_text(chart: DesignMap) -> str:
    a = chart.request.actuator
    return "continuous actuator" if a is None else (
        f"actuator {a.sample_rate_hz:g} Hz, {a.delay_samples} samples delay")


def plot_design_map(chart: DesignMap, path: Path) -> Path:
    """The (key, gamma) plane: whirl / whip shading, type-change curve, peak-force contours, Bautin point,
    the region meeting the target within the force limit; and the delay axis beside it."""
    plt = _pyplot()
    r = chart.request
    label, f = key_axis(r.key)
    x = np.array([k.hopf.value for k in chart.keys]) * f
    g = r.gammas / GAMMA_SCALE
    t = chart.table
    amp = t["amplitude_rms_bearing1"]
    sub = t["classification"] == "subcritical"
    regime = np.where(sub, 2, np.where(np.isfinite(amp), 0, 1)).astype(float)  # 0 whirl, 1 whirl->whip, 2 whip
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.5, 5.6), gridspec_kw={"width_ratios": [3.2, 1.3]})
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    cmap = ListedColormap(["#cfe8cf", "#f7dfb0", "#f2b8b5"])
    ax.pcolormesh(x, g, regime.T, cmap=cmap, vmin=-0.5, vmax=2.5, shading="nearest")
    handles = [Patch(color="#cfe8cf", label=f"whirl: stable cycle at +{r.speed_offset_rpm:g} rpm"),
               Patch(color="#f7dfb0", label=f"whirl turning into whip before +{r.speed_offset_rpm:g} rpm"),
               Patch(color="#f2b8b5", label="whip (sub-critical, c1 > 0)")]
    force = t["peak_control_force_n"]
    finite = np.isfinite(force) & (np.abs(r.gammas)[None, :] > 0)
    if finite.sum() > 4:
        fz = np.where(finite, force, np.nan)
        lo, hi = np.nanpercentile(fz, 5), np.nanmax(fz)
        if hi > lo > 0:
            levels = np.unique(np.round(np.geomspace(lo, hi, 6), 4))
            cs = ax.contour(x, g, fz.T, levels=levels, colors="#4a4a8a", linewidths=0.8)
            ax.clabel(cs, fmt=lambda v: f"{v:.3g} N", fontsize=7)
            handles.append(plt.Line2D([], [], color="#4a4a8a", lw=0.8, label="peak actuator force"))
    if r.target_rms is not None:
        ok = np.isfinite(amp) & (amp <= r.target_rms)
        if r.force_limit_n is not None:
            ok &= np.isfinite(force) & (force <= r.force_limit_n)
        if ok.any():
            ax.contourf(x, g, ok.T.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
            lim = "" if r.force_limit_n is None else f", force <= {r.force_limit_n:g} N"
            handles.append(Patch(facecolor="none", edgecolor="k", hatch="///",
                                 label=f"meets RMS <= {r.target_rms:g} c_r{lim}"))
    gtc = np.array([np.nan if k.gamma_type_change() is None else k.gamma_type_change() for k in chart.keys])
    ax.plot(x, gtc / GAMMA_SCALE, "k-", lw=1.6)
    handles.append(plt.Line2D([], [], color="k", lw=1.6, label="type change c1 = 0"))
    if r.actuator is not None:
        g0 = np.array([-k.c1_gamma0 / k.kappa.real for k in chart.keys])
        ax.plot(x, g0 / GAMMA_SCALE, "k--", lw=1.0)
        handles.append(plt.Line2D([], [], color="k", ls="--", lw=1.0, label="type change, continuous actuator"))
    for b in chart.bautin:
        ax.plot(b[r.key] * f, 0.0, "*", color="#b00020", ms=14, mec="k")
    if chart.bautin:
        handles.append(plt.Line2D([], [], marker="*", color="#b00020", mec="k", ls="", ms=12,
                                  label="Bautin point (c1 = 0 at gamma = 0)"))
    ax.set_ylim(g[0], g[-1])
    ax.set_xlim(x[0], x[-1])
    ax.set_xlabel(label)
    ax.set_ylabel("control coefficient gamma (1e13 N/m^3)")
    ax.set_title(f"{chart.scenario_name}: whirl/whip over {r.key} and gamma\n"
                 f"at +{r.speed_offset_rpm:g} rpm past omega_w, CMR order {r.order}, {_actuator_text(chart)}",
                 fontsize=10)
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    _delay_axis(ax2, chart)
    fig.tight_layout(rect=(0, 0.11, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _delay_axis(ax, chart: DesignMap) -> None:
    """Control efficiency Re(kappa H)/Re(kappa) against delay at 1, 2, 5 kHz, at the middle key value."""
    r = chart.request
    k = chart.keys[len(chart.keys) // 2]
    lam = k.onset.lam
    n = np.arange(0, max(10, r.delays_max) + 1)
    rates = sorted({1000.0, 2000.0, 5000.0} | ({r.actuator.sample_rate_hz} if r.actuator else set()))
    for rate in rates:
        eff = [(k.kappa * SampledActuator(rate, int(i)).transfer(2 * lam + np.conj(lam))).real / k.kappa.real
               for i in n]
        ax.plot(n, eff, "o-", ms=3, lw=1, label=f"{rate / 1000:g} kHz")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.axhline(0.0, color="k", lw=0.5, ls=":")
    label, f = key_axis(r.key)
    ax.set_xlabel("delay N (samples); lag = (N + 1/2) / f_s")
    ax.set_ylabel("control efficiency on c1 (1 = continuous)")
    ax.set_title(f"delay axis at {r.key} = {k.hopf.value * f:.4g} {label.split('(')[-1].rstrip(')')}\n"
                 "below 0 the actuator feeds the whirl", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)


def plot_hopf_curve(chart: DesignMap, path: Path) -> Path:
    """omega_w and the whirl ratio against the key (the Hopf curve), with the Bautin point marked."""
    plt = _pyplot()
    r = chart.request
    label, f = key_axis(r.key)
    x = np.array([k.hopf.value for k in chart.keys]) * f
    rpm = np.array([k.hopf.omega_w_rad_s for k in chart.keys]) * RPM_PER_RAD_S
    ratio = np.array([k.hopf.whirl_ratio for k in chart.keys])
    c1 = np.array([k.c1_gamma0 for k in chart.keys])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.8, 6.2), sharex=True)
    a1.plot(x, rpm, "-", color="#1f4e79", lw=1.5)
    a1.plot(x[c1 < 0], rpm[c1 < 0], "o", ms=4, color="#2e7d32", label="super-critical at gamma = 0 (whirl)")
    a1.plot(x[c1 >= 0], rpm[c1 >= 0], "s", ms=4, color="#c62828", label="sub-critical at gamma = 0 (whip)")
    a1.set_ylabel("instability speed omega_w (rpm)")
    a2.plot(x, ratio, "-", color="#1f4e79", lw=1.5)
    a2.set_ylabel("whirl ratio  omega_whirl / omega_w")
    a2.set_xlabel(label)
    for b in chart.bautin:
        for a in (a1, a2):
            a.axvline(b[r.key] * f, color="#b00020", lw=0.9, ls="--")
        unit = label.split("(")[-1].rstrip(")")
        a1.plot([], [], color="#b00020", ls="--", label=f"Bautin point {b[r.key] * f:.6g} {unit}")
    a1.legend(fontsize=8, loc="best")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.set_title(f"{chart.scenario_name}: Hopf curve over {r.key} (continuation)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
