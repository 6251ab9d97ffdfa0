"""Fig. 6: the spiral trajectory, position error before and after Hopfield compensation.

Section 4.2: 200 poses 25 ms apart over 5 s, RIGHT-ABOVE-UP; errors from the
identified model of the paper (Table 1 + Table 2) against the nominal one;
the Hopfield network with the paper's settings (Q = I, Λ = 0, μ_i = 1e6,
dq(0) = 0). The circuit runs for one control cycle (25 ms) per iteration;
its settling time, and the time our code needs per pose, are compared with
the cycle. Writes ``fig6_trajectory.csv``, ``fig6_timing.csv`` (wall times,
which differ run to run), ``fig6.json`` and ``fig6.png``.
"""

from __future__ import annotations

import pandas as pd

from ..compensate.hopfield import Hopfield, settling_time
from ..measure.paths import CYCLE_S, continuous_joints, spiral_poses
from ..model.pose import orientation_error_deg, pose_error, position_error_mm
from ..model.puma560 import puma560, puma560_actual
from ..timing import median_seconds
from .common import write_record, write_rows
from .pipeline import PAPER_HOPFIELD
from .plotting import COLOURS, figure, save


def compute(out, seed, quick=False):
    nominal, actual = puma560(), puma560_actual()
    t, T = spiral_poses()
    q0 = continuous_joints(T)
    one = Hopfield(nominal, actual, settle_s=CYCLE_S, iterations=1, **PAPER_HOPFIELD)
    two = Hopfield(nominal, actual, settle_s=CYCLE_S, iterations=2, **PAPER_HOPFIELD)
    r1, r2 = one.compensate(T, q0), two.compensate(T, q0)
    J = nominal.jacobian(q0)
    dx = pose_error(T, actual.fk(q0))
    settle = settling_time(J, dx, PAPER_HOPFIELD["Q"], PAPER_HOPFIELD["Lam"], PAPER_HOPFIELD["mu"])
    rows = []
    for k in range(t.size):
        rows.append({
            "t_s": float(t[k]), "x_mm": float(T[k, 0, 3]), "y_mm": float(T[k, 1, 3]), "z_mm": float(T[k, 2, 3]),
            "q5_rad": float(q0[k, 4]),
            "before_position_mm": float(position_error_mm(T[k], actual.fk(q0[k]))),
            "hopfield1_position_mm": float(position_error_mm(T[k], actual.fk(r1.q[k]))),
            "hopfield2_position_mm": float(position_error_mm(T[k], actual.fk(r2.q[k]))),
            "before_orientation_deg": float(orientation_error_deg(T[k], actual.fk(q0[k]))),
            "hopfield1_orientation_deg": float(orientation_error_deg(T[k], actual.fk(r1.q[k]))),
            "settling_time_ms": float(1e3 * settle[k]),
        })
    # the cost of one compensation, per pose: all 200 in one batch, and one pose at a time
    batch = median_seconds(lambda: one.compensate(T, q0), 7) / t.size
    single = median_seconds(lambda: [one.compensate(T[k], q0[k]) for k in range(20)], 7) / 20
    timing = [{"method": "hopfield_1_iteration", "mode": "batch_of_200", "us_per_point": 1e6 * batch},
              {"method": "hopfield_1_iteration", "mode": "single_pose", "us_per_point": 1e6 * single},
              {"method": "control_cycle", "mode": "paper", "us_per_point": 1e6 * CYCLE_S}]
    return [
        write_rows(out / "fig6_trajectory.csv", rows),
        write_rows(out / "fig6_timing.csv", timing),
        write_record(out, "fig6", seed, {"cycle_s": CYCLE_S, "hopfield": PAPER_HOPFIELD, "configuration":
                                         "RIGHT-ABOVE-UP at t = 0, then continuity; joint limits ignored",
                                         "model": "puma560_actual (Table 1 + Table 2) against puma560"},
                     nondeterministic_files=["fig6_timing.csv", "fig6.png"]),
    ]


def plot(out):
    df = pd.read_csv(out / "fig6_trajectory.csv")
    timing = pd.read_csv(out / "fig6_timing.csv")
    fig, axes = figure(1, 2, height_in=3.6)
    ax = axes[0]
    ax.plot(df.t_s, df.before_position_mm, color=COLOURS["before"], label="before compensation")
    ax.plot(df.t_s, df.hopfield1_position_mm, color=COLOURS["hopfield"], label="after one Hopfield iteration")
    ax.plot(df.t_s, df.hopfield2_position_mm, color=COLOURS["hopfield_tuned"], ls="--",
            label="after two iterations")
    ax.set_yscale("log")
    ax.set_xlabel("time along the trajectory (s)")
    ax.set_ylabel("position error (mm)")
    ax = axes[1]
    ax.plot(df.t_s, df.settling_time_ms, color="#9467bd", label="Hopfield circuit settling time (1 %)")
    single = float(timing[timing["mode"] == "single_pose"].us_per_point.iloc[0]) / 1e3
    batch = float(timing[timing["mode"] == "batch_of_200"].us_per_point.iloc[0]) / 1e3
    ax.axhline(CYCLE_S * 1e3, color="k", ls="--", lw=0.8, label="25 ms control cycle")
    ax.axhline(single, color=COLOURS["pisigma"], ls=":", label=f"our code, one pose ({single * 1e3:.0f} µs)")
    ax.axhline(batch, color=COLOURS["optimisation"], ls="-.", label=f"our code, per pose in a batch ({batch * 1e3:.1f} µs)")
    ax.set_yscale("log")
    ax.set_xlabel("time along the trajectory (s)")
    ax.set_ylabel("time (ms)")
    handles = axes[0].get_legend_handles_labels()
    h2 = ax.get_legend_handles_labels()
    fig.legend(handles[0] + h2[0], handles[1] + h2[1], loc="lower center", ncol=2, frameon=False,
               bbox_to_anchor=(0.5, 0.0), fontsize=7)
    return [save(fig, out / "fig6.png", (0.0, 0.25, 1.0, 1.0))]
