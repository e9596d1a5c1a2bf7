"""Provenance of a run for its log metadata: the git revision and the versions of the packages it used."""

from __future__ import annotations

import os


def git_revision() -> str:
    """The checkout's short revision, or \"unknown\" outside a git checkout."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    """Python's and each dependency's installed version."""
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for pkg in ("rotor-cosim", "numpy", "scipy", "fmpy", "python-can", "cantools", "mcap"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out
