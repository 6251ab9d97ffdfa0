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
    if not hasattr(model, "parameter_table"):
        return _chain_parameter_rows(result, identifiable)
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


def _sd_of(result):
    return (result.extra.get("posterior") or {}).get("sd") or {}


def _chain_parameter_rows(result, identifiable=None):
    """``parameters.csv`` of a placement chain: one row per error of :mod:`invcal.model.chain`'s layout.

    Columns ``joint, parameter, unit, nominal, error, identified, sd, free,
    identifiable``: ``joint`` the joint (or flange link, ``base``, ``marker
    NAME``, ``tool``), ``parameter`` the error's name after the joint's
    (``dx``, ``drz``, ``dtheta``...), ``nominal`` the nominal value where the
    error adds to one (joint offsets; the markers' start points), else 0;
    ``sd`` the posterior standard deviation (empty where not identified).
    """
    model = result.model
    frames = result.frame_errors is not None
    names = model.error_names(frames)
    values = np.concatenate([np.ravel(result.delta), result.frame_errors if frames else []])
    free = np.asarray(result.free, bool)
    ident = free if identifiable is None else np.asarray(identifiable, bool)
    sd = _sd_of(result)
    offsets = dict(zip(model.offset_index(), model.offsets))
    markers = model.marker_points.ravel() if frames and model.marker_names else None
    rows = []
    for k, name in enumerate(names):
        nominal = float(offsets.get(k, 0.0))
        if name.startswith("dmarker_"):
            joint, axis_unit = f"marker {name[8:].rsplit('_', 2)[0]}", name.rsplit("_", 2)[-2:]
            parameter, unit = "d" + axis_unit[0], axis_unit[1]
            nominal = float(markers[k - model.n_kinematic - 6])
        elif name.startswith(("dbase_", "dtool_")):
            frame, axis, unit = name[1:].split("_")
            joint, parameter = frame, "d" + axis
        else:
            joint, rest = name.rsplit(".", 1)
            parameter, unit = rest.rsplit("_", 1)
        rows.append({"joint": joint, "parameter": parameter, "unit": unit, "nominal": nominal,
                     "error": float(values[k]), "identified": nominal + float(values[k]),
                     "sd": sd.get(name, ""), "free": bool(free[k]), "identifiable": bool(ident[k])})
    return rows


def _finite(x):
    """A JSON-safe number: None for inf / NaN."""
    return float(x) if x is not None and np.isfinite(x) else None


def summary_json(result, meas, options) -> dict:
    """``summary.json`` of ``invcal identify``: the status and the figures a script reads.

    ``status, success, iterations, seconds, n_free, condition_number`` (of
    the column-scaled Jacobian of the free errors at the result),
    ``position_rms_mm / _mean_mm / _max_mm`` over the measured points (and
    ``by_marker``), the noise estimate, the loss and its scale, the outlying
    rows, what stopped the solver (``stopping``: the test, its tolerance, the final dual infeasibility)
    and the engine, and the options.
    """
    e = result.residuals
    dist = np.linalg.norm(np.nan_to_num(e[:, :3]), axis=1)
    extra = result.extra
    post = extra.get("posterior") or {}
    out = {
        "status": result.status, "success": bool(result.success), "method": result.method,
        "iterations": int(result.iterations), "seconds": float(result.time_s), "n_free": int(result.free.sum()),
        "n_held": len(extra.get("dropped", [])), "condition_number": _finite(extra.get("condition_number")),
        "position_rms_mm": float(np.sqrt(np.mean(dist**2))), "position_mean_mm": float(dist.mean()),
        "position_max_mm": float(dist.max()), "n_points": int(dist.size),
        "noise_mm": _finite(post.get("noise_mm")), "loss": extra.get("loss", "l2"),
        "loss_scale_mm": _finite(extra.get("loss_scale_mm")),
        "outliers": [(str(meas.point_id[i]) or str(i + 1))
                     + (f" {meas.marker[i]}" if getattr(meas, "marker", ()) else "") for i in extra.get("outliers", [])],
        "options": options,
    }
    if extra.get("stopping"):
        out["stopping"] = {k: extra["stopping"].get(k) for k in ("test", "tol", "dual_infeasibility")}
        out["engine"] = extra.get("engine")
        if extra.get("rows"):
            out["rows_evaluated_by"] = extra["rows"]
    if not extra.get("position_only"):
        ang = np.degrees(np.linalg.norm(e[:, 3:], axis=1))
        out.update(orientation_rms_deg=float(np.sqrt(np.mean(ang**2))), orientation_max_deg=float(ang.max()))
    markers = tuple(getattr(meas, "marker", ()) or ())
    if markers:
        names = np.array(markers)
        out["by_marker"] = {m: {"position_rms_mm": float(np.sqrt(np.mean(dist[names == m] ** 2))),
                                "n_points": int(np.sum(names == m))} for m in dict.fromkeys(markers)}
    return out


def posterior_lines(result) -> list:
    """``report.md`` lines: each free parameter's posterior SD, the strong correlations, the condition number."""
    post = result.extra.get("posterior") or {}
    sd = post.get("sd") or {}
    lines = ["", "## Uncertainty (posterior covariance, Gauss-Newton at the result)", ""]
    prior = result.extra.get("prior_sd")
    noise = post.get("noise_mm")
    lines.append(f"- measurement noise per coordinate: {noise:.4g} mm "
                 + ("(estimated: residual sum of squares over the degrees of freedom left)"
                    if result.extra.get("noise_mm") is None or prior is None else "")
                 if noise is not None else "- measurement noise: not estimated")
    if prior is not None:
        finite = np.isfinite(prior)
        lines.append(f"- prior: Gaussian on {int(finite.sum())} kinematic errors (maximum a posteriori), the base, "
                     "tool and markers without")
    cond = post.get("condition_number")
    if cond is not None:
        lines.append(f"- condition number of the kept set (column-scaled Jacobian of the free errors at the result): "
                     f"{cond:.4g}")
    strong = post.get("correlated") or []
    if strong:
        lines.append(f"- correlations above {0.9:g} in magnitude ({len(strong)}; these pairs trade against each "
                     "other, measure poses that separate them):")
        lines += [f"  - `{a}` and `{b}`: {r:+.3f}" for a, b, r in strong[:40]]
        if len(strong) > 40:
            lines.append(f"  - ... and {len(strong) - 40} more")
    else:
        lines.append("- no correlation above 0.9 in magnitude")
    if sd:
        lines += ["", "| parameter | identified error | posterior SD |", "|---|---|---|"]
        names = result.model.error_names(result.frame_errors is not None)
        values = np.concatenate([np.ravel(result.delta), result.frame_errors if result.frame_errors is not None
                                 else []])
        for name, value, f in zip(names, values, result.free):
            if f and name in sd:
                lines.append(f"| `{name}` | {value:.6g} | {sd[name]:.3g} |")
    outliers = result.extra.get("outliers")
    if outliers is not None:
        title = (f"## Outlying rows ({result.extra.get('loss')} loss, scale "
                 f"{result.extra.get('loss_scale_mm', float('nan')):.4g} mm)")
        lines += ["", title, ""]
        if outliers:
            norms = np.linalg.norm(np.nan_to_num(result.residuals[:, :3]), axis=1)
            lines += [f"- row {i + 1}: residual {norms[i]:.4g} mm" for i in outliers[:100]]
        else:
            lines.append("- none")
    return lines


def residual_columns(result, point_id) -> dict:
    """Columns of ``residuals.csv``: per point, position (mm) and orientation (deg) errors before and after.

    Position-only measurements have no orientation columns; their position
    residual components ``dx_mm, dy_mm, dz_mm`` (measured minus model, after) are given instead.
    Values are floats (``point_id`` strings, the 1-based row where empty).
    """
    position_only = bool(result.extra.get("position_only"))
    b, a = result.residuals_before, result.residuals
    cols = {"point_id": [pid or str(k + 1) for k, pid in enumerate(point_id)],
            "position_before_mm": np.linalg.norm(b[:, :3], axis=1)}
    if not position_only:
        cols["orientation_before_deg"] = np.degrees(np.linalg.norm(b[:, 3:], axis=1))
    cols["position_after_mm"] = np.linalg.norm(a[:, :3], axis=1)
    if position_only:
        cols.update(dx_mm=a[:, 0].copy(), dy_mm=a[:, 1].copy(), dz_mm=a[:, 2].copy())
    else:
        cols["orientation_after_deg"] = np.degrees(np.linalg.norm(a[:, 3:], axis=1))
    return cols


def _fmt_stats(stats, tag, orientation=True, label=None):
    ori = (f"{stats[f'{tag}_orientation_deg_mean']:.4f} | {stats[f'{tag}_orientation_deg_sd']:.4f} | "
           f"{stats[f'{tag}_orientation_deg_max']:.4f}") if orientation else "not measured | | "
    return (f"| {label or tag} | {stats[f'{tag}_position_mm_mean']:.4f} | {stats[f'{tag}_position_mm_sd']:.4f} | "
            f"{stats[f'{tag}_position_mm_max']:.4f} | {ori} |")


def _pose_line(T):
    from ..model.rotations import quaternion_from_matrix

    qw, qx, qy, qz = quaternion_from_matrix(T[:3, :3])
    x, y, z = T[:3, 3]
    return f"x {x:.4f}, y {y:.4f}, z {z:.4f} mm; quaternion (w, x, y, z) ({qw:.8f}, {qx:.8f}, {qy:.8f}, {qz:.8f})"


#: The frame convention, one sentence (``report.md``; README "Conventions").
CONVENTION = ("Convention for redundant parameters: where a D-H error does exactly what a base or tool error does, "
              "the D-H error is held at nominal and the base or tool absorbs it (a fixed priority: base, tool, "
              "then the links from the base; not the solver's numerical choice), so the identified base is the "
              "frame in which the nominal first link is exact, and the identified tool is expressed in the nominal "
              "last link's frame")


def convention_sentence(result) -> str:
    """The convention, with the parameters it holds at nominal in this identification."""
    held = result.extra.get("redundant") or []
    return f"{CONVENTION}; held at nominal here: {', '.join(f'`{n}`' for n in held) or 'none'}."


def summary_numbers(result) -> str:
    """``4.62 mm (nominal model as given) -> 1.43 mm (registered) -> 0.0044 mm (identified)``, and orientation."""
    stats = result.statistics()
    extra = result.extra
    orientation = not extra.get("position_only")
    given = extra.get("as_given") or {}
    registered = "registration" in extra
    before_label = "nominal model registered onto the measurements" if registered else "nominal model"
    pos = [f"{stats['before_position_mm_mean']:.4f} mm ({before_label})",
           f"{stats['after_position_mm_mean']:.4f} mm (identified)"]
    ori = [f"{stats['before_orientation_deg_mean']:.4f}", f"{stats['after_orientation_deg_mean']:.4f} deg"]
    if given.get("meaningful"):
        pos.insert(0, f"{given['position_mm_mean']:.4f} mm (nominal model as given, no registration)")
        if "orientation_deg_mean" in given:
            ori.insert(0, f"{given['orientation_deg_mean']:.4f}")
    text = "position error " + " -> ".join(pos)
    text += (", orientation " + " -> ".join(ori)) if orientation else ", orientation not measured"
    return text + " (means)"


def report_markdown(result, info, robot_source, measurement_source, weights) -> str:
    """``report.md`` of an identification (``info``: the identifiability analysis to report).

    Written for a failed solve too (the only file then): the status and the
    reason come first.
    """
    stats = result.statistics()
    extra = result.extra
    orientation = not extra.get("position_only")
    hayati = [str(i + 1) for i in np.flatnonzero(getattr(result.model, "hayati", []))]
    frames = result.frame_errors is not None
    what = (f"D-H errors, base frame and tool {extra.get('tool') or 'frame'}" if frames else "D-H errors")
    lines = [f"# Identification of {result.model.name or 'robot'}", ""]
    if not result.success:
        lines += [f"**The identification failed ({result.status}): only this report was written, no "
                  "`identified.toml`, `parameters.csv` or `residuals.csv`.**"
                  + (f" Why: {result.message}." if result.message else ""), ""]
    lines += [
        f"- robot file: `{robot_source}`",
        f"- measurements: `{measurement_source}` ({result.residuals.shape[0]} "
        + ("poses)" if orientation else "positions: position-only, orientation not measured)"),
        f"- method: {result.method}, status **{result.status}**, {result.iterations} iterations, "
        f"{result.time_s:.3f} s" + (f" ({result.message})" if result.message else ""),
        *([f"- stopped by: {extra['stopping']['test']}"
           + (f"; final {'gradient inf-norm' if result.method == 'bfgs' else 'dual infeasibility'} "
              f"{extra['stopping']['dual_infeasibility']:.3g}"
              if extra["stopping"].get("dual_infeasibility") is not None else "")
           + (f" ({extra['engine']} engine" + (f", rows by {extra['rows']}" if extra.get("rows") else "") + ")"
              if extra.get("engine") else "")] if extra.get("stopping") else []),
        (f"- weights: Q = diag(1, 1, 1, L², L², L²) / mm², L = {weights.balance_mm_per_rad:g} mm/rad" if orientation
         else "- residuals: measured minus model position (mm), unweighted"),
        (f"- Hayati links (β identified instead of d): {', '.join(hayati) or 'none'}" if hasattr(result.model, "hayati")
         else f"- placement chain: {result.model.n} joints ({', '.join(result.model.joint_names)}), errors in each "
         "joint's axis frame (invcal.model.chain)"),
        f"- parameters identified: {int(result.free.sum())} of {result.free.size} ({what})",
    ]
    if "registration" in extra:
        reg = extra["registration"]
        lines.append(f"- start: closed-form registration (Kabsch) of the nominal model onto the measurements, "
                     f"RMS {reg['rms_mm']:.4f} mm; " + reg.get("description", f"{reg['iterations']} iterations"))
    markers = getattr(result.robot, "marker_names", ())
    if frames and markers:
        lines += [f"- identified base (robot base frame in the instrument frame): {_pose_line(result.robot.base)}",
                  *[f"- identified marker `{m}` (a point in the {result.robot.flange_name} frame): x {p[0]:.4f}, "
                    f"y {p[1]:.4f}, z {p[2]:.4f} mm" for m, p in zip(markers, result.robot.marker_points)],
                  f"- {convention_sentence(result)}"]
    elif frames:
        lines += [f"- identified base (robot base frame in the instrument frame): {_pose_line(result.robot.base)}",
                  f"- identified tool (measured {extra.get('tool') or 'frame'} in the flange frame): "
                  f"{_pose_line(result.robot.tool)}"
                  + (" (a point: its rotation is not identified)" if extra.get("tool") == "point" else ""),
                  f"- {convention_sentence(result)}"]
    lines.append(f"- errors: {summary_numbers(result)}")
    given = extra.get("as_given") or {}
    if "as_given" in extra and not given.get("meaningful"):
        lines.append("- no error is given for the nominal model as it stands: the measurements are positions in the "
                     "instrument's frame and the robot file has no [base] to put the robot there, so the first "
                     "meaningful figure is after registering the nominal model")
    warnings = extra.get("warnings") or []
    if warnings or extra.get("unexcited"):
        lines += ["", "## Warnings", ""]
        if extra.get("unexcited"):
            lines.append(f"- not moving in the measurements: {'; '.join(extra['unexcited'])}. The parameters only "
                         f"its motion would tell apart are held at nominal: "
                         f"{', '.join(extra.get('unexcited_held') or []) or 'none'}; the identified model holds at "
                         "that joint's measured value only")
        lines += [f"- {w}" for w in warnings]
    lines += [
        "",
        "## Errors on the measured " + ("poses" if orientation else "positions"),
        "",
        "| | position mean (mm) | SD | max | orientation mean (deg) | SD | max |",
        "|---|---|---|---|---|---|---|",
    ]
    if given.get("meaningful"):
        ori = f"{given['orientation_deg_mean']:.4f} | | " if "orientation_deg_mean" in given else "not measured | | "
        lines.append(f"| nominal as given | {given['position_mm_mean']:.4f} | | | {ori} |")
    lines += [
        _fmt_stats(stats, "before", orientation,
                   "before (nominal, registered)" if "registration" in extra else "before (nominal)"),
        _fmt_stats(stats, "after", orientation, "after" if result.success else "after (solver's last iterate)"),
        "",
        "## Identifiability (column-scaled identification Jacobian)",
        "",
    ]
    cond = extra.get("condition_number")
    if cond is not None:
        start = extra.get("condition_number_start")
        lines.append(f"- condition number of the {int(result.free.sum())} free parameters: {cond:.4g} at the "
                     "identified model" + (f", {start:.4g} at the start" if start is not None else ""))
    if info is not None:
        lines += [
            f"- all {len(info.names)} parameters that move anything measured, at the start model: rank {info.rank}, "
            f"condition number {info.condition_number:.4g}"
            + (" (infinite: they include the redundant ones held at nominal)" if not np.isfinite(info.condition_number)
               else ""),
            f"- observability indices O1 {info.O1:.4g}, O2 {info.O2:.4g}, O3 {info.O3:.4g}, O4 {info.O4:.4g}",
            f"- unidentifiable combinations (null space): {'; '.join(info.null_space) or 'none'}",
        ]
        if info.absorbed:
            lines += ["- what absorbs what (each parameter left out, as the identified ones that do what it does):",
                      *[f"  - `{a}`" for a in info.absorbed]]
    if extra.get("no_effect"):
        lines.append(f"- no effect on the measurements (left at zero): {', '.join(extra['no_effect'])}")
    lines += [f"- left at zero error (held at nominal): {', '.join(extra.get('dropped', [])) or 'none'}"]
    if extra.get("not_chosen"):
        lines.append(f"- not chosen (--free): {len(extra['not_chosen'])} errors")
    lines += posterior_lines(result)
    lines.append("")
    return "\n".join(lines)
