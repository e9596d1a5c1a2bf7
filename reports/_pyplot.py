"""The one matplotlib entry point of the reports: the non-interactive Agg backend and the PNG writer."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: str | Path, *, dpi: int = 100, keep: list | None = None) -> str:
    """Write ``fig`` as a PNG and close it; returns the path.

    ``keep``, when given, receives the (closed but still readable) Figure, so tests can read the titles and axis
    labels of exactly what was written.
    """
    plt = pyplot()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    if keep is not None:
        keep.append(fig)
    return str(path)
