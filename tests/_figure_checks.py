"""Shared check of a written figure: the PNG exists, the title names the case, the axes are labelled with units."""

from __future__ import annotations

from pathlib import Path

PNG = b"\x89PNG\r\n\x1a\n"


def assert_figure(fig, path, *title_parts: str) -> None:
    """The PNG exists; the title (suptitle or an axes title) has every part; every axes with data has x and y
    labels that carry a unit in parentheses."""
    assert Path(path).read_bytes()[:8] == PNG
    titles = [fig.get_suptitle()] + [ax.get_title() for ax in fig.axes]
    text = "\n".join(titles)
    for part in title_parts:
        assert part in text, (part, text)
    data_axes = [ax for ax in fig.axes if ax.lines or ax.collections or ax.patches]
    assert data_axes
    for ax in data_axes:
        # a panel sharing its x axis with the one below may leave the label to it
        xlabel = ax.get_xlabel() or " ".join(a.get_xlabel() for a in ax.get_shared_x_axes().get_siblings(ax))
        assert "(" in xlabel and ")" in xlabel, xlabel
        assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel(), ax.get_ylabel()
