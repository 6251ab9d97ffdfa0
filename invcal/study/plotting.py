"""One figure style for every study: page width, labelled axes with units, legends."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from ..fileio import atomic_write_bytes  # noqa: E402

#: Width of a journal page's text block (inches) and the default height.
PAGE_WIDTH_IN = 6.5
STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.2,
    "savefig.dpi": 200,
    "figure.dpi": 100,
}
COLOURS = {
    "before": "#7f7f7f", "kinematic_calibration": "#9467bd", "optimisation": "#2ca02c", "pisigma": "#1f77b4",
    "pisigma_lms": "#17becf", "hopfield": "#d62728", "hopfield_tuned": "#ff7f0e", "newton_raphson": "#8c564b",
    "hybrid": "#e377c2", "polynomial": "#bcbd22",
}


def figure(rows=1, cols=1, height_in=3.0, **kwargs):
    """A page-width figure and its axes."""
    plt.rcParams.update(STYLE)
    return plt.subplots(rows, cols, figsize=(PAGE_WIDTH_IN, height_in), **kwargs)


def legend_below(fig, ax, ncol=4, rows=1):
    """One legend for the figure, under the axes; returns the layout rectangle for :func:`save`."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, bbox_to_anchor=(0.5, 0.0))
    return (0.0, 0.02 + 0.065 * rows, 1.0, 1.0)


def save(fig, path, rect=None):
    """Write a PNG atomically and close the figure; returns the path."""
    import io

    buf = io.BytesIO()
    fig.tight_layout(rect=rect)
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path
