"""Validation of an identified model on held-out measurements: prediction only, no refitting.

The identified model (its base frame, chain, tool or markers, all as
identified) predicts every held-out measurement at its commanded joints; the
errors are the measured minus the predicted positions (mm) in the
instrument's frame, and the orientation errors (deg) where orientations were
measured. Nothing is re-registered: a held-out session on another day, with
the instrument moved, shows up as a large error, as it would in use.
"""

from __future__ import annotations

import numpy as np

from ..identify.identification import marker_rows, residuals_of


def validation_rows(robot, meas) -> list:
    """Rows of ``points.csv``: one per measured point, with the prediction and its error.

    Columns ``point_id`` (the pose), ``marker`` (where measured), the measured
    ``x_mm, y_mm, z_mm``, the predicted ``pred_x_mm ...``, their difference
    ``dx_mm, dy_mm, dz_mm`` (measured minus predicted), ``position_error_mm``
    and, with orientations, ``orientation_error_deg``.
    """
    e = residuals_of(robot, meas)
    measured = np.asarray(meas.T)[:, :3, 3]
    predicted = measured - e[:, :3]
    markers = tuple(getattr(meas, "marker", ()) or ())
    rows = []
    for k in range(len(meas)):
        row = {"point_id": meas.point_id[k] or str(k + 1)}
        if markers:
            row["marker"] = markers[k]
        row.update({f"{a}_mm": float(measured[k, j]) for j, a in enumerate("xyz")})
        row.update({f"pred_{a}_mm": float(predicted[k, j]) for j, a in enumerate("xyz")})
        row.update({f"d{a}_mm": float(e[k, j]) for j, a in enumerate("xyz")})
        row["position_error_mm"] = float(np.linalg.norm(e[k, :3]))
        if meas.orientation and not markers:
            row["orientation_error_deg"] = float(np.degrees(np.linalg.norm(e[k, 3:])))
        rows.append(row)
    return rows


def _stats(dist) -> dict:
    return {"position_rms_mm": float(np.sqrt(np.mean(dist**2))), "position_mean_mm": float(np.mean(dist)),
            "position_max_mm": float(np.max(dist)), "n_points": int(dist.size)}


def validation_summary(robot, meas) -> dict:
    """``summary.json`` of ``invcal validate``.

    ``{position_rms_mm, position_mean_mm, position_max_mm, n_points, by_marker:
    {NAME: {position_rms_mm, position_mean_mm, position_max_mm, n_points}}}``
    and, with measured orientations, ``orientation_rms_deg``,
    ``orientation_mean_deg``, ``orientation_max_deg``.
    """
    marker_rows(robot, meas)  # a marker the model does not have: one line naming it
    e = residuals_of(robot, meas)
    dist = np.linalg.norm(e[:, :3], axis=1)
    out = _stats(dist)
    markers = tuple(getattr(meas, "marker", ()) or ())
    names = np.array(markers) if markers else np.array([""] * len(meas))
    out["by_marker"] = {m or "point": _stats(dist[names == m]) for m in dict.fromkeys(names)}
    if meas.orientation and not markers:
        ang = np.degrees(np.linalg.norm(e[:, 3:], axis=1))
        out.update(orientation_rms_deg=float(np.sqrt(np.mean(ang**2))), orientation_mean_deg=float(ang.mean()),
                   orientation_max_deg=float(ang.max()))
    return out
