"""Fig. 4: learning curves of the six pi-sigma networks, the paper's LMS and the stronger training.

Writes ``fig4_learning_curves.csv`` (``training, epoch, joint, rms_deg``: RMS
training error of the network of that joint's correction, in degrees,
before training (epoch 0) and after each epoch) and ``fig4.png``.
"""

from __future__ import annotations

import pandas as pd

from .common import write_record, write_rows
from .plotting import figure, legend_below, save
from .tuning import run_tuned

#: The paper's target: the joint transducers' resolution (deg).
TRANSDUCER_RESOLUTION_DEG = 0.1


def compute(out, seed, quick=False):
    cal = run_tuned(out, seed, quick)
    rows = []
    for training, name in (("lms", "pisigma_lms"), ("lm", "pisigma")):
        curve = cal.compensators[name].learning_curve_
        for epoch in range(curve.shape[0]):
            for j in range(curve.shape[1]):
                rows.append({"training": training, "epoch": epoch, "joint": j + 1, "rms_deg": float(curve[epoch, j])})
    return [write_rows(out / "fig4_learning_curves.csv", rows),
            write_record(out, "fig4", seed, {"quick": quick, "training_points": int(cal.data.subsets.training.size)})]


def plot(out):
    df = pd.read_csv(out / "fig4_learning_curves.csv")
    fig, axes = figure(1, 2, height_in=3.3, sharey=True)
    titles = {"lms": "asynchronous batch LMS (the paper's)", "lm": "Levenberg-Marquardt, re-encoded inputs"}
    for ax, training in zip(axes, ("lms", "lm")):
        part = df[df.training == training]
        for j, group in part.groupby("joint"):
            ax.plot(group.epoch, group.rms_deg, label=f"joint {j}")
        ax.axhline(TRANSDUCER_RESOLUTION_DEG, color="k", ls="--", lw=0.8, label="0.1° (transducer resolution)")
        ax.set_yscale("log")
        ax.set_xlabel("epoch" if training == "lms" else "iteration")
        ax.set_title(titles[training])
    axes[0].set_ylabel("RMS training error (deg)")
    rect = legend_below(fig, axes[0], ncol=4, rows=2)
    return [save(fig, out / "fig4.png", rect)]
