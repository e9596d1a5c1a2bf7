"""PNG plots of the linear analysis: Campbell diagram and stability map ."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.stability import RPM_PER_RAD_S, CampbellData
from reports._pyplot import pyplot as _pyplot


def plot_campbell(data: CampbellData, instability_speed_rad_s: float, path: Path) -> Path:
    plt = _pyplot()
    rpm = data.speeds_rad_s * RPM_PER_RAD_S
    fig, ax = plt.subplots(figsize=(7, 4.5))
    freq = data.eigenvalues.imag / (2 * np.pi)
    for k in range(freq.shape[1]):
        fw = data.forward[:, k]
        ax.plot(rpm[fw], freq[fw, k], "b.", ms=3)
        ax.plot(rpm[~fw], freq[~fw, k], "r.", ms=3)
    ax.plot(rpm, data.speeds_rad_s / (2 * np.pi), "k--", lw=0.8, label="1x")
    ax.plot(rpm, 0.5 * data.speeds_rad_s / (2 * np.pi), "k:", lw=0.8, label="0.5x")
    ax.axvline(instability_speed_rad_s * RPM_PER_RAD_S, color="g", lw=1, label="instability speed")
    ax.plot([], [], "b.", label="forward whirl")
    ax.plot([], [], "r.", label="backward whirl")
    ax.set_xlabel("speed (rpm)")
    ax.set_ylabel("damped natural frequency (Hz)")
    ax.set_ylim(0, np.nanmax(freq) * 1.05)
    ax.legend(fontsize=8)
    ax.set_title("Campbell diagram")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_stability_map(data: CampbellData, instability_speed_rad_s: float, path: Path) -> Path:
    plt = _pyplot()
    rpm = data.speeds_rad_s * RPM_PER_RAD_S
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    lam = data.eigenvalues
    logdec = -2 * np.pi * lam.real / np.abs(lam.imag)
    for k in range(lam.shape[1]):
        ax1.plot(rpm, lam[:, k].real, lw=1)
        ax2.plot(rpm, logdec[:, k], lw=1)
    for ax in (ax1, ax2):
        ax.axhline(0, color="k", lw=0.6)
        ax.axvline(instability_speed_rad_s * RPM_PER_RAD_S, color="g", lw=1)
    ax1.set_ylabel("Re(lambda) (1/s)")
    ax2.set_ylabel("log decrement (-)")
    ax2.set_xlabel("speed (rpm)")
    ax1.set_title("Stability map (lowest modes)")
    ax2.set_ylim(-0.5, max(2.0, float(np.nanpercentile(logdec, 90))))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
