"""PNG plots of the linear analysis: Campbell diagram and stability map of the tracked modes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.stability import CampbellData
from plant.units import RPM_PER_RAD_S
from reports._pyplot import pyplot, save_png
from reports.case import case_label, titled

CRITICAL_COLOUR = "tab:green"
HALF_COLOUR = "tab:orange"
# the other modes: tab10 without its green (the critical mode's colour)
MODE_COLOURS = ("tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive",
                "tab:cyan", "navy", "gold", "black")


def _case(data: CampbellData) -> str:
    length = None if np.isnan(data.bearing_length_m) else data.bearing_length_m
    return case_label(bearing_length_m=length, gamma=data.gamma)


def _onset(data: CampbellData, omega_w: float) -> tuple[int, float]:
    """Column of the critical mode and its frequency (Hz) at omega_w, interpolated on the grid."""
    k = data.critical_mode(omega_w)
    f = np.interp(omega_w, data.speeds_rad_s, data.eigenvalues[:, k].imag / (2 * np.pi))
    return k, float(f)


def plot_campbell(data: CampbellData, instability_speed_rad_s: float, path: Path, *, keep: list | None = None) -> Path:
    """Damped natural frequencies of the tracked modes against speed: all of them, and a zoom on the onset.

    Forward and backward whirl (from the eigenvector's orbit sense at bearing 1) are blue and red; the mode that
    goes unstable at omega_w is drawn in green. The zoom shows where the 0.5x line meets it.
    """
    plt = pyplot()
    w = instability_speed_rad_s
    rpm = data.speeds_rad_s * RPM_PER_RAD_S
    freq = data.eigenvalues.imag / (2 * np.pi)
    k_crit, f_w = _onset(data, w)
    fig, (ax_all, ax_zoom) = plt.subplots(1, 2, figsize=(10, 4.6), layout="constrained",
                                          gridspec_kw={"width_ratios": [1, 1.4]})
    zoom_top = 2.5 * f_w
    for ax in (ax_all, ax_zoom):
        for k in range(freq.shape[1]):
            fw = data.forward[:, k]
            ax.plot(rpm, freq[:, k], "-", color="0.75", lw=0.6, zorder=1)
            ax.plot(rpm[fw], freq[fw, k], ".", color="tab:blue", ms=3, zorder=2)
            ax.plot(rpm[~fw], freq[~fw, k], ".", color="tab:red", ms=3, zorder=2)
        ax.plot(rpm, freq[:, k_crit], "-", color=CRITICAL_COLOUR, lw=1.6, zorder=3)
        ax.plot(rpm, data.speeds_rad_s / (2 * np.pi), "k--", lw=0.9)
        ax.plot(rpm, 0.5 * data.speeds_rad_s / (2 * np.pi), "--", color=HALF_COLOUR, lw=1.2, zorder=5)
        ax.axvline(w * RPM_PER_RAD_S, color=CRITICAL_COLOUR, lw=0.8, ls="-.")
        ax.set_xlabel("speed (rpm)")
        ax.set_ylabel("damped natural frequency (Hz)")
        ax.set_xlim(rpm[0], rpm[-1])
    ax_all.set_ylim(0, np.nanmax(freq) * 1.05)
    ax_all.axhspan(0, zoom_top, color="0.9", zorder=0)
    ax_all.set_title("all tracked modes (shaded: zoom)", fontsize=9)
    ax_zoom.set_ylim(0, zoom_top)
    ax_zoom.set_title("zoom on the onset", fontsize=9)
    ax_zoom.plot([w * RPM_PER_RAD_S], [f_w], "o", mfc="none", mec="k", ms=8, zorder=4)
    ax_zoom.annotate(f"ω_w = {w * RPM_PER_RAD_S:.1f} rpm\n{f_w:.2f} Hz", (w * RPM_PER_RAD_S, f_w),
                     xytext=(12, -34), textcoords="offset points", fontsize=8,
                     arrowprops={"arrowstyle": "-", "lw": 0.6})
    handles = [
        plt.Line2D([], [], ls="", marker=".", color="tab:blue", label="forward whirl"),
        plt.Line2D([], [], ls="", marker=".", color="tab:red", label="backward whirl"),
        plt.Line2D([], [], color=CRITICAL_COLOUR, lw=1.6, label="critical mode"),
        plt.Line2D([], [], color="k", ls="--", lw=0.9, label="1x"),
        plt.Line2D([], [], color=HALF_COLOUR, ls="--", lw=1.2, label="0.5x"),
        plt.Line2D([], [], color=CRITICAL_COLOUR, ls="-.", lw=0.8, label="ω_w"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=6, fontsize=8, frameon=False)
    fig.suptitle(titled("Campbell diagram", _case(data)), fontsize=10)
    return Path(save_png(fig, path, keep=keep))


def plot_stability_map(data: CampbellData, instability_speed_rad_s: float, path: Path, *,
                       keep: list | None = None) -> Path:
    """Real part and log decrement of the tracked modes against speed; the critical mode crosses zero at omega_w."""
    plt = pyplot()
    w = instability_speed_rad_s
    rpm = data.speeds_rad_s * RPM_PER_RAD_S
    lam = data.eigenvalues
    logdec = -2 * np.pi * lam.real / np.abs(lam.imag)
    k_crit, f_w = _onset(data, w)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True, layout="constrained")
    f0 = lam[0].imag / (2 * np.pi)
    for k in range(lam.shape[1]):
        crit = k == k_crit
        colour = MODE_COLOURS[k % len(MODE_COLOURS)]
        style = {"color": CRITICAL_COLOUR, "lw": 2.2, "zorder": 3} if crit else {"color": colour, "lw": 1}
        sense = "forward" if data.forward[0, k] else "backward"
        label = f"critical mode ({f_w:.2f} Hz at ω_w)" if crit else f"{f0[k]:.1f} Hz, {sense}"
        ax1.plot(rpm, lam[:, k].real, label=label, **style)
        ax2.plot(rpm, logdec[:, k], **style)
    for ax in (ax1, ax2):
        ax.axhline(0, color="k", lw=0.6)
        ax.axvline(w * RPM_PER_RAD_S, color="k", lw=0.8, ls="-.")
    ax1.text(w * RPM_PER_RAD_S, 1.0, f" ω_w = {w * RPM_PER_RAD_S:.1f} rpm", transform=ax1.get_xaxis_transform(),
             va="bottom", ha="center", fontsize=8)
    ax1.set_ylabel("Re(λ) (1/s)")
    ax2.set_ylabel("log decrement (-)")
    ax2.set_xlabel("speed (rpm)")
    ax2.set_xlim(rpm[0], rpm[-1])
    ax2.set_ylim(-0.5, max(2.0, float(np.nanpercentile(logdec, 90))))
    fig.legend(*ax1.get_legend_handles_labels(), loc="outside right upper", fontsize=7, frameon=False,
               title="mode (frequency at\nthe slowest speed)", title_fontsize=7)
    fig.suptitle(titled("Stability map: tracked modes (eigenvector continuity)", _case(data)), fontsize=10)
    return Path(save_png(fig, path, keep=keep))
