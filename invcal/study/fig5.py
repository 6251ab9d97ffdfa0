"""Fig. 5: per-pose errors of the 100 test poses, sorted: before, after the network, after optimisation.

Writes ``fig5_sorted.csv`` (``method, rank, position_mm, orientation_deg``,
each method's errors sorted ascending separately) and ``fig5.png``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..evaluate.accuracy import evaluate
from .common import write_record, write_rows
from .plotting import COLOURS, figure, legend_below, save
from .tuning import run_tuned

SHOWN = ("before", "pisigma_lms", "pisigma", "optimisation")
LABELS = {"before": "before compensation", "pisigma_lms": "after the network (paper's LMS)",
          "pisigma": "after the network (stronger training)", "optimisation": "after optimisation"}


def compute(out, seed, quick=False):
    cal = run_tuned(out, seed, quick)
    test = cal.data.subsets.test
    rows = []
    for method in SHOWN:
        pos, ori = evaluate(cal.truth, cal.data.desired[test], cal.compensate(method, test).q)
        for rank, (p, o) in enumerate(zip(np.sort(pos), np.sort(ori)), start=1):
            rows.append({"method": method, "rank": rank, "position_mm": float(p), "orientation_deg": float(o)})
    return [write_rows(out / "fig5_sorted.csv", rows), write_record(out, "fig5", seed, {"quick": quick})]


def plot(out):
    df = pd.read_csv(out / "fig5_sorted.csv")
    fig, axes = figure(1, 2, height_in=3.2)
    for method in SHOWN:
        part = df[df.method == method]
        for ax, col in zip(axes, ("position_mm", "orientation_deg")):
            ax.plot(part["rank"], part[col], label=LABELS[method], color=COLOURS[method])
    axes[0].set_ylabel("position error (mm)")
    axes[1].set_ylabel("orientation error (deg)")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xlabel("test pose (sorted by error)")
    rect = legend_below(fig, axes[0], ncol=2, rows=2)
    return [save(fig, out / "fig5.png", rect)]
