"""Figs. 7-9: compensation near the wrist singularity.

The path ``q = (π/2, -π/2, π/4, π/4, θ5, 0)``, ``θ5`` from -45° to 45°
(singular at 0), errors from the paper's identified model (Table 1 +
Table 2) against the nominal one; one iteration of each method:

* Newton-Raphson (eq. 4, nominal Jacobian): the step it takes, also where
  :class:`invcal.compensate.newton.NewtonRaphson` refuses it (``near_singular``,
  ``correction_too_large``; marked in the CSV);
* the Hopfield network with the paper's settings (Q = I, Λ = 0, μ = 1e6),
  run for one 25 ms control cycle and to its stable state;
* the Hopfield network with a tuned regularisation ``Λ = λ I`` (stable
  state; ``λ`` chosen by ``studies/tuning.py`` on validation paths of the
  tuning robots, read from ``tuning.csv``);
* optimisation (the identified model's inverse kinematics; within about 2°
  of the singularity the exact solution lies 1-2 rad away and the solver
  does not reach it in 500 iterations, which the status records).

Writes ``fig7_9.csv`` (per θ5 and method: position error mm, orientation
error deg, largest joint correction rad, status), ``fig7_9.json`` and
``fig7.png`` (position), ``fig8.png`` (orientation), ``fig9.png`` (joint
corrections).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..compensate.hopfield import Hopfield
from ..compensate.newton import NewtonRaphson
from ..compensate.optimisation import KinematicCalibration
from ..measure.paths import CYCLE_S, singular_path
from ..model.pose import orientation_error_deg, position_error_mm
from ..model.puma560 import puma560, puma560_actual
from .common import write_record, write_rows
from .pipeline import PAPER_HOPFIELD
from .plotting import COLOURS, figure, save
from .tuning import read_tuned


def method_labels(tuned_lambda) -> dict:
    """Legend label per method; ``tuned_lambda`` the Λ of ``hopfield_tuned`` (``tuning.csv``)."""
    return {
        "newton_raphson": "Newton-Raphson",
        "hopfield_25ms": "Hopfield, paper's settings, one 25 ms cycle",
        "hopfield": "Hopfield, paper's settings, stable state",
        "hopfield_tuned": f"Hopfield, Λ = {tuned_lambda:g} I (tuned), stable state",
        "optimisation": "optimisation",
    }

STYLES = {"newton_raphson": dict(color=COLOURS["newton_raphson"], ls="-.", lw=1.8, zorder=4, marker="o", ms=2.5,
                                  markevery=10),
          "hopfield_25ms": dict(color=COLOURS["hopfield"], ls="--"),
          "hopfield": dict(color=COLOURS["hopfield"]),
          "hopfield_tuned": dict(color=COLOURS["hopfield_tuned"]),
          "optimisation": dict(color=COLOURS["optimisation"], ls=":")}


def compute(out, seed, quick=False):
    tuned_lambda = read_tuned(out).hopfield_lambda
    nominal, actual = puma560(), puma560_actual()
    q0 = singular_path(81 if quick else 201)
    T = nominal.fk(q0)
    comps = {
        "newton_raphson": NewtonRaphson(nominal, actual, iterations=1),
        "hopfield_25ms": Hopfield(nominal, actual, settle_s=CYCLE_S, **PAPER_HOPFIELD),
        "hopfield": Hopfield(nominal, actual, **PAPER_HOPFIELD),
        "hopfield_tuned": Hopfield(nominal, actual, Q=PAPER_HOPFIELD["Q"], Lam=tuned_lambda, mu=PAPER_HOPFIELD["mu"]),
        # near θ5 = 0 the exact solution lies 1-2 rad away: give the solver the iterations to get there
        "optimisation": KinematicCalibration(actual, max_iter=500),
    }
    rows = [{"theta5_rad": float(q0[k, 4]), "method": "before", "position_mm": float(p), "orientation_deg": float(o),
             "max_correction_rad": 0.0, "status": "ok"}
            for k, (p, o) in enumerate(zip(position_error_mm(T, actual.fk(q0)), orientation_error_deg(T, actual.fk(q0))))]
    for name, comp in comps.items():
        res = comp.compensate(T, q0)
        q = q0 + np.nan_to_num(res.dq, nan=0.0)  # the step as computed, even where it was refused
        pos, ori = position_error_mm(T, actual.fk(q)), orientation_error_deg(T, actual.fk(q))
        for k in range(q0.shape[0]):
            rows.append({"theta5_rad": float(q0[k, 4]), "method": name, "position_mm": float(pos[k]),
                         "orientation_deg": float(ori[k]), "max_correction_rad": float(np.max(np.abs(res.dq[k]))),
                         "status": str(res.status[k])})
    return [write_rows(out / "fig7_9.csv", rows),
            write_record(out, "fig7_9", seed, {"quick": quick, "points": int(q0.shape[0]), "hopfield": PAPER_HOPFIELD,
                                               "tuned_lambda": tuned_lambda, "cycle_s": CYCLE_S,
                                               "methods": method_labels(tuned_lambda)})]


def plot(out):
    """Figs. 7-9 from ``fig7_9.csv``.

    Newton-Raphson is drawn dash-dotted with dots on top of the Hopfield curves it coincides with; a failed
    point (not converged, or a refused step) is an ``x`` of its method's colour; a value at or below the
    floor, where only rounding is left, is drawn at the floor as a ``v``; the legend, one entry per meaning,
    sits below the axes with room for all of it.
    """
    import json

    from matplotlib.lines import Line2D

    df = pd.read_csv(out / "fig7_9.csv")
    labels_m = method_labels(json.loads((out / "fig7_9.json").read_text())["config"]["tuned_lambda"])
    written = []
    # below these floors the errors are rounding (optimisation solves to 1e-9 mm); above the
    # ceiling only Newton-Raphson's step at the singular point itself (~1e16 rad)
    limits = {"position_mm": (1e-4, 20.0), "orientation_deg": (1e-4, 10.0), "max_correction_rad": (1e-3, 100.0)}
    for name, column, label, log in (("fig7", "position_mm", "position error (mm)", True),
                                     ("fig8", "orientation_deg", "orientation error (deg)", True),
                                     ("fig9", "max_correction_rad", "largest joint correction (rad)", True)):
        fig, ax = figure(1, 1, height_in=4.0)
        low, high = limits[column]
        if column != "max_correction_rad":
            before = df[df.method == "before"]
            ax.plot(before.theta5_rad, before[column], color=COLOURS["before"], label="before compensation")
        any_failed = any_floor = any_ceiling = False
        for method, label_m in labels_m.items():
            part = df[df.method == method]
            raw = part[column].where(np.isfinite(part[column]))
            values = raw.clip(low, high)
            ax.plot(part.theta5_rad, values, label=label_m, **STYLES[method])
            colour = STYLES[method]["color"]
            failed = part[~part.status.isin(["ok", "converged"])]
            if len(failed):
                any_failed = True
                ax.plot(failed.theta5_rad, failed[column].clip(low, high), "x", ms=4, color=colour, zorder=5)
            floor, ceiling = part[raw <= low], part[raw >= high]
            if len(floor):
                any_floor = True
                ax.plot(floor.theta5_rad[::8], np.full(len(floor[::8]), low), "v", ms=4, color=colour, zorder=5)
            if len(ceiling):
                any_ceiling = True
                ax.plot(ceiling.theta5_rad, np.full(len(ceiling), high), "^", ms=4, color=colour, zorder=5)
        handles, labels = ax.get_legend_handles_labels()
        grey = "0.35"
        if any_failed:
            handles.append(Line2D([], [], ls="", marker="x", color=grey))
            labels.append("not converged (Hopfield, optimisation) or step refused (Newton-Raphson)")
        if any_floor:
            handles.append(Line2D([], [], ls="", marker="v", color=grey))
            labels.append(f"at or below {low:g} (rounding; drawn at the floor)")
        if any_ceiling:
            handles.append(Line2D([], [], ls="", marker="^", color=grey))
            labels.append(f"at or above {high:g} (drawn at the ceiling)")
        if log:
            ax.set_yscale("log")
        ax.set_ylim(low * 0.6, high * 1.6)
        ax.set_xlabel("joint 5 value θ5 (rad)")
        ax.set_ylabel(label)
        fig.legend(handles, labels, loc="lower center", ncol=2, frameon=False, bbox_to_anchor=(0.5, 0.0),
                   fontsize=7)
        rows = -(-len(handles) // 2)
        written.append(save(fig, out / f"{name}.png", (0.0, 0.03 + 0.043 * rows, 1.0, 1.0)))
    return written
