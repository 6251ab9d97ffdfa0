"""Files written by ``invcal identify``: identified robot, parameter and residual tables, report."""

from __future__ import annotations

import numpy as np

from ..model.parameters import N_COLUMNS, link_columns


def parameter_rows(result, identifiable=None):
    """Rows of ``parameters.csv``: one per D-H error, then the base and tool errors if identified.

    Columns: ``link, parameter, unit, nominal, error, identified, free,
    identifiable``; ``nominal``, ``error`` and ``identified`` are in ``unit``
    (mm or rad). Base and tool rows (``link`` ``base`` / ``tool``) give the
    error transform's translation and rotation vector, applied as
    ``B' = B P(δ)``, ``X' = X P(δ)`` (:mod:`invcal.model.parameters`); their
    ``nominal`` is 0.
    """
    model = result.model
    table = model.parameter_table
    n4 = N_COLUMNS * model.n
    free_all = np.asarray(result.free, bool)
    ident_all = free_all if identifiable is None else np.asarray(identifiable, bool)
    free = free_all[:n4].reshape(model.n, N_COLUMNS)
    ident = ident_all[:n4].reshape(model.n, N_COLUMNS)
    rows = []
    for i in range(model.n):
        for c, col in enumerate(link_columns(bool(model.hayati[i]))):
            quantity, unit = col.split("_")
            nominal = table[i, c]
            if quantity == "theta":
                quantity = "theta_offset"
            rows.append({
                "link": i + 1, "parameter": quantity, "unit": unit,
                "nominal": float(nominal), "error": float(result.delta[i, c]),
                "identified": float(nominal + result.delta[i, c]),
                "free": bool(free[i, c]), "identifiable": bool(ident[i, c]),
            })
    if result.frame_errors is not None:
        from ..model.parameters import FRAME_NAMES

        for k, name in enumerate(FRAME_NAMES):
            frame, axis, unit = name[1:].split("_")
            rows.append({"link": frame, "parameter": axis, "unit": unit, "nominal": 0.0,
                         "error": float(result.frame_errors[k]), "identified": float(result.frame_errors[k]),
                         "free": bool(free_all[n4 + k]), "identifiable": bool(ident_all[n4 + k])})
    return rows


def residual_rows(result, point_id):
    """Rows of ``residuals.csv``: per point, position (mm) and orientation (deg) errors before and after.

    Position-only measurements have no orientation columns; their position
    residual components ``dx_mm, dy_mm, dz_mm`` (measured minus model, after) are given instead.
    """
    position_only = bool(result.extra.get("position_only"))
    rows = []
    for k, pid in enumerate(point_id):
        b, a = result.residuals_before[k], result.residuals[k]
        row = {"point_id": pid or str(k + 1), "position_before_mm": float(np.linalg.norm(b[:3]))}
        if not position_only:
            row["orientation_before_deg"] = float(np.degrees(np.linalg.norm(b[3:])))
        row["position_after_mm"] = float(np.linalg.norm(a[:3]))
        if position_only:
            row.update(dx_mm=float(a[0]), dy_mm=float(a[1]), dz_mm=float(a[2]))
        else:
            row["orientation_after_deg"] = float(np.degrees(np.linalg.norm(a[3:])))
        rows.append(row)
    return rows


def _fmt_stats(stats, tag, orientation=True):
    ori = (f"{stats[f'{tag}_orientation_deg_mean']:.4f} | {stats[f'{tag}_orientation_deg_sd']:.4f} | "
           f"{stats[f'{tag}_orientation_deg_max']:.4f}") if orientation else "not measured | | "
    return (f"| {tag} | {stats[f'{tag}_position_mm_mean']:.4f} | {stats[f'{tag}_position_mm_sd']:.4f} | "
            f"{stats[f'{tag}_position_mm_max']:.4f} | {ori} |")


def _pose_line(T):
    from ..model.rotations import quaternion_from_matrix

    qw, qx, qy, qz = quaternion_from_matrix(T[:3, :3])
    x, y, z = T[:3, 3]
    return f"x {x:.4f}, y {y:.4f}, z {z:.4f} mm; quaternion (w, x, y, z) ({qw:.8f}, {qx:.8f}, {qy:.8f}, {qz:.8f})"


def report_markdown(result, info, robot_source, measurement_source, weights) -> str:
    """``report.md`` of an identification (``info``: the identifiability analysis to report)."""
    stats = result.statistics()
    extra = result.extra
    orientation = not extra.get("position_only")
    hayati = [str(i + 1) for i in np.flatnonzero(result.model.hayati)]
    frames = result.frame_errors is not None
    what = (f"D-H errors, base frame and tool {extra.get('tool') or 'frame'}" if frames else "D-H errors")
    lines = [
        f"# Identification of {result.model.name or 'robot'}",
        "",
        f"- robot file: `{robot_source}`",
        f"- measurements: `{measurement_source}` ({result.residuals.shape[0]} "
        + ("poses)" if orientation else "positions: position-only, orientation not measured)"),
        f"- method: {result.method}, status **{result.status}**, {result.iterations} iterations, "
        f"{result.time_s:.3f} s" + (f" ({result.message})" if result.message else ""),
        (f"- weights: Q = diag(1, 1, 1, L², L², L²) / mm², L = {weights.balance_mm_per_rad:g} mm/rad" if orientation
         else "- residuals: measured minus model position (mm), unweighted"),
        f"- Hayati links (β identified instead of d): {', '.join(hayati) or 'none'}",
        f"- parameters identified: {int(result.free.sum())} of {result.free.size} ({what})",
    ]
    if "registration" in extra:
        reg = extra["registration"]
        lines.append(f"- start: closed-form registration (Kabsch) of the nominal model onto the measurements, "
                     f"RMS {reg['rms_mm']:.4f} mm after {reg['iterations']} iterations")
    if frames:
        lines += [f"- identified base (robot base frame in the instrument frame): {_pose_line(result.robot.base)}",
                  f"- identified tool (measured {extra.get('tool') or 'frame'} in the flange frame): "
                  f"{_pose_line(result.robot.tool)}"
                  + (" (a point: its rotation is not identified)" if extra.get("tool") == "point" else "")]
    lines += [
        "",
        "## Errors on the measured " + ("poses" if orientation else "positions"),
        "",
        "| | position mean (mm) | SD | max | orientation mean (deg) | SD | max |",
        "|---|---|---|---|---|---|---|",
        _fmt_stats(stats, "before", orientation),
        _fmt_stats(stats, "after", orientation),
        "",
        "## Identifiability (column-scaled identification Jacobian at the start model)",
        "",
    ]
    if info is not None:
        lines += [
            f"- rank {info.rank} of {len(info.names)}, condition number {info.condition_number:.4g}",
            f"- observability indices O1 {info.O1:.4g}, O2 {info.O2:.4g}, O3 {info.O3:.4g}, O4 {info.O4:.4g}",
            f"- unidentifiable combinations (null space): {'; '.join(info.null_space) or 'none'}",
            "- what absorbs what (each parameter left out, as the identified ones that do what it does):",
            *[f"  - `{a}`" for a in info.absorbed],
        ]
    if extra.get("no_effect"):
        lines.append(f"- no effect on the measurements (left at zero): {', '.join(extra['no_effect'])}")
    lines += [f"- left at zero error (not identifiable): {', '.join(extra.get('dropped', [])) or 'none'}", ""]
    return "\n".join(lines)
