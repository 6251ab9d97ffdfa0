"""``invcal identify``: kinematic identification from a measurement file."""

from __future__ import annotations

import argparse
import difflib
import fnmatch
import re
import sys

import numpy as np

from .common import (
    UsageError,
    add_link_options,
    check_output_dir,
    real_number,
    robot_from_args,
)

#: The default prior's *shape* (SD of every kinematic length and angle error), its scale estimated from the
#: data with the noise (``identify(..., estimate_prior=True)``): the generalisation study's recommendation
#: (``invcal/study/generalisation.py``; ``results/generalisation.json`` ``recommendation``, which
#: ``tests/test_generalisation.py`` holds these to): the shape chosen on validation robots, the estimated scale
#: chosen over a fixed prior and over none by the least worst-case regret across robots built as the prior
#: assumes and worse. With a tracker's micrometres it also steadies the near-redundant directions that made
#: the exact-Hessian solve crawl (benchmark row ``tracker_convergence``).
DEFAULT_PRIOR_MM = 1.0
DEFAULT_PRIOR_DEG = 0.2
#: The files a successful identification writes, in this order (a failed one writes report.md and summary.json).
FILES = ("identified.toml", "parameters.csv", "residuals.csv", "summary.json", "report.md")


def _cmd_identify(args) -> int:
    from ..fileio import atomic_write_text, columns_to_csv, rows_to_csv
    from ..identify.identification import PoseWeights, identify
    from ..identify.report import (
        parameter_rows,
        report_markdown,
        residual_columns,
        summary_json,
        summary_numbers,
    )
    from ..measure.measurements import read_measurements
    from ..model.robotfile import robot_to_toml
    from ..provenance import write_json

    out = check_output_dir(args.out)  # before any work: a file, or a folder that cannot be written
    robot = robot_from_args(args.robot, args)
    meas = read_measurements(args.measurements, robot)
    if getattr(meas, "occluded", ()):
        print(f"invcal: note: skipped {len(meas.occluded)} rows of {args.measurements} with no position (markers "
              f"not seen), e.g. row {meas.occluded[0]}", file=sys.stderr)
    model = robot if args.no_hayati or not hasattr(robot, "with_hayati") else robot.with_hayati()
    weights = PoseWeights(args.balance)
    frames = not args.no_frames
    if args.marker_frame and len(dict.fromkeys(getattr(meas, "marker", ()) or ())) < 3:
        raise UsageError(f"--marker-frame: {args.measurements} needs three or more markers (a marker column), "
                         "which define the hand's frame")
    if getattr(meas, "marker", ()) and not hasattr(robot, "with_markers"):
        raise UsageError(f"{args.measurements}: the rows measure several markers (a marker column); {args.robot} is a "
                         "D-H robot with one measured point: give a placement-form robot file or a URDF")
    options = identify_options(args, model, meas, frames)
    prior_sd, estimate_prior = options["prior_sd"], options["estimate_prior"]
    if args.tool == "frame" and not meas.orientation:
        raise UsageError(f"{args.measurements}: position-only (no qw, qx, qy, qz columns): a tool frame's rotation "
                         "cannot be identified from positions; use --tool point")
    if args.no_frames and args.tool is not None:
        raise UsageError("--tool applies to the tool identified with the frames; drop --no-frames or --tool")
    if args.no_frames and not meas.orientation and not robot.has_frames:
        raise UsageError(f"{args.measurements}: position-only measurements (a tracker's) are in the instrument's frame "
                         f"and of a point on the tool, but {args.robot} has no [base] and [tool] and --no-frames "
                         "would not identify them; drop --no-frames")
    # bad data (too few measurements, a failed registration, parameters the data cannot determine) raises an
    # InputError before the progress line: one line, exit 2, nothing written; Ctrl-C raises KeyboardInterrupt
    # (exit 130, nothing written)
    result = identify(model, meas, weights, progress=lambda line: print(line, file=sys.stderr, flush=True),
                      **options)
    report = report_markdown(result, result.identifiability, args.robot, args.measurements, weights)
    summary = summary_json(result, meas, {
        "free": args.free or ["all"], "prior": None if prior_sd is None else (args.prior or {
            "mm": DEFAULT_PRIOR_MM if args.prior_mm is None else args.prior_mm,
            "deg": DEFAULT_PRIOR_DEG if args.prior_deg is None else args.prior_deg,
            "scale": "estimated" if estimate_prior else "as given",
            "factor": result.extra.get("prior_factor")}),
        "loss": args.loss, "hessian": args.hessian})
    if not result.success:
        write_json(out / "summary.json", summary)
        atomic_write_text(out / "report.md", report)
        stale = [name for name in FILES[:-2] if (out / name).exists()]
        print(f"invcal: identification failed: {result.status} after {result.iterations} iterations"
              + (f" ({result.message})" if result.message else "")
              + f"; only {out / 'report.md'} and {out / 'summary.json'} were written (they say why)"
              + (f"; the {', '.join(stale)} already in {out} are from an earlier run" if stale else ""),
              file=sys.stderr)
        return 1
    identified = result.robot.renamed(f"{robot.name or 'robot'}_identified")
    if args.marker_frame:
        identified = identified.with_marker_frame()
    texts = {
        "identified.toml": robot_to_toml(identified),
        "parameters.csv": rows_to_csv(parameter_rows(result, result.free)),
        "residuals.csv": columns_to_csv(residual_columns(result, meas.point_id)),
    }
    for name, text in texts.items():
        atomic_write_text(out / name, text)
    write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", report)
    stats = result.statistics()
    extra = result.extra
    if extra.get("unexcited"):
        print(f"invcal: warning: not moving in the measurements: {'; '.join(extra['unexcited'])}; held at nominal "
              f"the parameters only its motion would separate: {', '.join(extra['unexcited_held']) or 'none'} (the "
              "identified model holds at that joint's measured value only)", file=sys.stderr)
    for warning in extra.get("warnings", []):
        print(f"invcal: warning: {warning}", file=sys.stderr)
    if stats["after_position_mm_mean"] > 5.0:
        print(f"invcal: warning: the identified model still misses the measurements by "
              f"{stats['after_position_mm_mean']:.1f} mm on average; is the instrument frame the one the robot file "
              "assumes (identify the base and tool), and are the joint columns the commanded ones?", file=sys.stderr)
    held = extra.get("dropped", [])
    print(f"{result.status}: {int(result.free.sum())} parameters, {len(held)} held at nominal"
          + (" (report.md says what absorbs them)" if held else "")
          + f"; {summary_numbers(result)}; wrote {', '.join(FILES)} in {out}")
    return 0


def identify_options(args, model, meas, frames) -> dict:
    """The keyword arguments (besides the weights) ``invcal identify`` passes to
    :func:`invcal.identify.identification.identify` for parsed ``args``: the one place its defaults live.

    The default prior (no ``--prior*`` option) is a shape whose scale the data
    set (``estimate_prior``); a prior the user gives is taken as given.
    """
    names = _error_names(model, meas, frames)
    prior_sd = prior_choice(args, names)
    estimate = prior_sd is not None and args.prior is None and args.prior_mm is None and args.prior_deg is None
    return {"method": args.method, "frames": frames, "tool": args.tool, "choose": free_choice(args.free, names),
            "prior_sd": prior_sd, "noise_mm": args.noise_mm, "loss": args.loss, "loss_scale_mm": args.loss_scale,
            "hessian": args.hessian, "estimate_prior": estimate}


def _error_names(model, meas, frames):
    """The error names identify will use (a chain gets the measurements' markers)."""
    from ..identify.identification import with_measured_markers

    return with_measured_markers(model, meas).error_names(frames)


def _is_offset(name: str) -> bool:
    return name.endswith((".dtheta_rad", ".doffset_mm")) or bool(re.fullmatch(r"dtheta\d+_rad", name))


def _is_frame(name: str) -> bool:
    return name.startswith(("dbase_", "dtool_", "dmarker_"))


def free_choice(words, names):
    """``--free`` as a bool mask over ``names`` (None: all), or a one-line UsageError.

    ``all``: every error (the convention then holds the redundant ones);
    ``offsets``: the joint offsets, with the base and tool (or markers);
    otherwise names and glob patterns (``fnmatch``) of kinematic errors, the
    base and tool (or markers) always with them.
    """
    if words is None or list(words) == ["all"]:
        return None
    words = list(words)
    if "all" in words and len(words) > 1:
        raise UsageError("--free all cannot be combined with names")
    mask = np.array([_is_frame(n) for n in names])
    for word in words:
        if word == "offsets":
            mask |= np.array([_is_offset(n) for n in names])
            continue
        hit = np.array([fnmatch.fnmatchcase(n, word) for n in names])
        if not hit.any():
            close = difflib.get_close_matches(word, names, n=3, cutoff=0.5)
            raise UsageError(f"--free {word}: no such parameter" + (f" (did you mean {', '.join(close)}?)" if close
                             else f"; the names are like {names[0]}, {names[-1]}; `invcal identify ... --free all` "
                             "lists them in parameters.csv"))
        mask |= hit
    return mask


def prior_choice(args, names):
    """Prior standard deviations over ``names`` (inf: none) from --prior-mm/--prior-deg or --prior FILE; or None."""
    if args.prior is not None and (args.prior_mm is not None or args.prior_deg is not None):
        raise UsageError("give --prior FILE or --prior-mm/--prior-deg, not both")
    kinematic = np.array([not _is_frame(n) for n in names])
    if args.prior is not None:
        return _read_prior(args.prior, names)
    if args.no_prior:
        if args.prior_mm is not None or args.prior_deg is not None:
            raise UsageError("--no-prior cannot be combined with --prior-mm/--prior-deg")
        return None
    sd = np.full(len(names), np.inf)
    length = np.array([n.endswith("_mm") for n in names])
    sd[kinematic & length] = DEFAULT_PRIOR_MM if args.prior_mm is None else args.prior_mm
    sd[kinematic & ~length] = np.radians(DEFAULT_PRIOR_DEG if args.prior_deg is None else args.prior_deg)
    return sd


def _read_prior(path, names):
    """``--prior FILE``: CSV ``parameter, sd`` (sd in the parameter's own unit, the suffix of its name)."""
    import csv
    import io

    from ..fileio import read_user_text

    text = read_user_text(path, "prior file", UsageError, encoding="utf-8-sig")
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader, [])]
    for col in ("parameter", "sd"):
        if col not in header:
            raise UsageError(f"{path}: missing column {col!r} (columns: parameter, sd; sd in the parameter's unit)")
    ip, isd = header.index("parameter"), header.index("sd")
    sd = np.full(len(names), np.inf)
    index = {n: k for k, n in enumerate(names)}
    for row, fields in enumerate(reader, start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        name = fields[ip].strip()
        if name not in index:
            close = difflib.get_close_matches(name, names, n=2, cutoff=0.5)
            raise UsageError(f"{path}: row {row}, column parameter: no parameter {name!r}"
                             + (f" (did you mean {', '.join(close)}?)" if close else ""))
        try:
            value = float(fields[isd])
        except ValueError:
            raise UsageError(f"{path}: row {row}, column sd: not a number: {fields[isd]!r}") from None
        if not value > 0:
            raise UsageError(f"{path}: row {row}, column sd: must be positive (inf: no prior), got {fields[isd]!r}")
        sd[index[name]] = value
    return sd


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    ident = sub.add_parser(
        "identify",
        help="identify D-H errors, base and tool from measured poses or positions",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Weighted nonlinear least squares over the identifiable D-H errors and the base and tool "
        "frames (the robot base in the instrument's frame; the measured point or frame on the flange), solved by "
        "IPOPT from a closed-form (Kabsch) registration of the nominal model onto the measurements, so the "
        "instrument may stand anywhere. A measurement file without qw, qx, qy, qz is position-only (a laser "
        "tracker): positions are fitted and the tool is a point. Parameters the measurements cannot tell apart "
        "are held at nominal and reported, by one convention: a D-H error that duplicates a base or tool error "
        "(d1 and theta1, the last link's four) stays at nominal and the base or tool absorbs it, so the base is the "
        "frame in which the nominal first link is exact. Nearly parallel consecutive axes get Hayati's beta instead "
        "of d. Writes OUT/identified.toml (with [base] and [tool]), OUT/parameters.csv, OUT/residuals.csv and "
        "OUT/report.md; if the solve fails, only OUT/report.md. A joint that never moves in the measurements is "
        "not an error: the parameters only its motion would separate are held at nominal too, with a warning.",
        epilog="exit statuses:\n"
        "  0    identified; the files written\n"
        "  1    the solve failed or is not identifiable at the solution: only OUT/report.md is written (it says why)\n"
        "  2    bad input: the files, OUT not a writable directory, too few measurements for the free parameters,\n"
        "       a registration that fails (points on one line), parameters the measurements cannot determine;\n"
        "       one line on stderr, nothing written\n"
        "  130  interrupted (Ctrl-C): nothing written\n\n"
        "examples:\n  invcal identify puma560 measurements.csv --out identified/\n"
        "  invcal identify puma560 tracker.csv --out identified/    # position-only: base + reflector point",
    )
    ident.add_argument("robot", metavar="ROBOT", help="robot file (TOML or URDF) or built-in name")
    ident.add_argument("measurements", metavar="MEASUREMENTS.csv", help="measurement file")
    ident.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ident.add_argument("--balance", type=real_number(minimum=0.0, maximum=1e6), default=500.0, metavar="L",
                       help="position/orientation balance L in mm/rad: Q = diag(1,1,1,L^2,L^2,L^2) (default 500)")
    ident.add_argument("--method", choices=("ipopt", "bfgs"), default="ipopt",
                       help="ipopt: IPOPT with exact derivatives (default; success only on Solve_Succeeded); bfgs: "
                            "the paper's quasi-Newton search (SciPy BFGS, exact gradient)")
    ident.add_argument("--no-hayati", action="store_true", help="keep plain D-H on parallel axes")
    ident.add_argument("--no-frames", action="store_true",
                       help="identify the D-H errors only, not the base and tool frames (the paper's model)")
    ident.add_argument("--tool", choices=("point", "frame"), default=None,
                       help="what is measured on the tool: a point (3 parameters) or a frame (6); default point for "
                            "position-only files, frame otherwise")
    ident.add_argument("--free", nargs="+", metavar="WHAT", default=None,
                       help="which errors to identify: 'all' (default), 'offsets' (joint offsets, with the base and "
                       "tool or markers), or parameter names and glob patterns (e.g. 'arm_3_joint.*' "
                       "'*.dtheta_rad'); the base and tool (markers) always come with them, and the convention "
                       "holds the redundant ones at nominal")
    ident.add_argument("--prior-mm", type=real_number(positive=True), default=None, metavar="S",
                       help=f"Gaussian prior SD (mm) on every kinematic length error, taken as given: the maximum "
                       f"a posteriori estimate, the base, tool and markers without (default: a prior of shape "
                       f"{DEFAULT_PRIOR_MM:g} mm / {DEFAULT_PRIOR_DEG:g} deg whose scale is estimated from the data)")
    ident.add_argument("--prior-deg", type=real_number(positive=True), default=None, metavar="S",
                       help="Gaussian prior SD (deg) on every kinematic angle error, taken as given (default: see "
                       "--prior-mm)")
    ident.add_argument("--no-prior", action="store_true",
                       help="least squares without a prior (the maximum likelihood estimate)")
    ident.add_argument("--prior", default=None, metavar="FILE",
                       help="prior SDs per parameter: CSV with columns parameter, sd (in the parameter's own unit, "
                       "the suffix of its name: mm or rad)")
    ident.add_argument("--noise-mm", type=real_number(positive=True), default=None, metavar="S",
                       help="measurement noise per coordinate that weighs the data against the prior (default: "
                       "estimated from the fit)")
    ident.add_argument("--loss", choices=("l2", "huber", "cauchy"), default="l2",
                       help="loss on each measured point's residual: l2 (least squares, default), or robust huber "
                       "or cauchy, which let gross outliers (listed in report.md) weigh less")
    ident.add_argument("--loss-scale", type=real_number(positive=True), default=None, metavar="MM",
                       help="the robust loss's scale (mm; default twice the median residual of a least-squares "
                       "fit)")
    ident.add_argument("--hessian", choices=("gauss-newton", "exact"), default="gauss-newton",
                       help="second derivatives for IPOPT: gauss-newton (default: J^T J, positive semidefinite) "
                       "or exact")
    ident.add_argument("--marker-frame", action="store_true",
                       help="with three or more markers: also write the tool frame they define (origin their "
                       "centroid, z the normal of their plane, x towards the first) as identified.toml's [tool], "
                       "the markers re-expressed in it, so compensate can aim that frame")
    add_link_options(ident)
    ident.set_defaults(func=_cmd_identify)
