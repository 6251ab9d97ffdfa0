"""``invcal evaluate``: accuracy of poses measured after compensation (ISO 9283)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .common import (
    FRAME_HELP,
    UsageError,
    add_link_options,
    check_output_dir,
    load_identified,
    require_frame,
    robot_from_args,
)

#: A median error this many times the other frame's makes evaluate warn that the frame looks wrong.
FRAME_SUSPICION = 10.0


def _cmd_evaluate(args) -> int:
    from ..compensate.workflow import to_instrument
    from ..evaluate.iso9283 import evaluate_measurements, matched_targets
    from ..fileio import atomic_write_text, rows_to_csv
    from ..measure.measurements import read_measurements, read_pose_table
    from ..model.pose import position_error_mm

    if args.out is not None:
        check_output_dir(args.out)
    robot = robot_from_args(args.robot, args)
    if args.frame == "base" and args.identified is None:
        raise UsageError("--frame base needs --identified IDENTIFIED.toml: its [base] maps the targets into the "
                         "instrument frame the measurements are in; or give --frame instrument")
    identified = load_identified(args.identified, robot, args.robot) if args.identified else None
    frame = require_frame(args.frame, identified, args.identified)
    targets = read_pose_table(args.targets, robot, joints="optional", kind="targets")
    meas = read_measurements(args.measurements, robot)
    if getattr(meas, "marker", ()):
        raise UsageError(f"{args.measurements}, column marker: the rows measure markers, but evaluate compares the "
                         "measured end frame (the identified [tool]: its point or frame) with the targets; measure "
                         "the end point, or compare the markers with the identified model's predictions yourself")
    rows, poses = evaluate_measurements(targets, meas, to_instrument(targets.T, frame, identified))
    warning = None
    if identified is not None and identified.has_frames:
        # the same measurements against the targets read in the other frame: a far better fit there
        # means the targets are in that frame (a silent error of millimetres otherwise)
        other = "base" if frame == "instrument" else "instrument"
        idx = matched_targets(targets, meas)
        alt = position_error_mm(to_instrument(targets.T, other, identified)[idx], meas.T)
        here = float(np.median([r["position_error_mm"] for r in rows]))
        there = float(np.median(alt))
        if here > FRAME_SUSPICION * there and here > 0.0:
            warning = (f"the targets look like they are in the {other} frame, not the {frame} frame: median "
                       f"position error {here:.4g} mm as given, {there:.4g} mm with --frame {other}")
            print(f"invcal: warning: {warning}", file=sys.stderr)
    pos = np.array([r["position_error_mm"] for r in rows])
    repeated = [p for p in poses if p["measurements"] > 1]
    lines = [f"# Evaluation of `{args.measurements}` against `{args.targets}`", "",
             f"{len(rows)} measurements of {len(poses)} poses; targets in the {frame} frame"
             + (f" (mapped into the instrument frame by the [base] of `{args.identified}`)"
                if frame == "base" and identified is not None and identified.has_frames else "") + ".", "",
             *([f"**Warning:** {warning}.", ""] if warning else []),
             "| | mean | SD | max |", "|---|---|---|---|",
             f"| position error (mm) | {pos.mean():.4f} | {pos.std(ddof=1) if pos.size > 1 else 0:.4f} | {pos.max():.4f} |"]
    if meas.orientation:
        ori = np.array([r["orientation_error_deg"] for r in rows])
        lines.append(f"| orientation error (deg) | {ori.mean():.4f} | {ori.std(ddof=1) if ori.size > 1 else 0:.4f} | "
                     f"{ori.max():.4f} |")
    else:
        lines.append("| orientation error (deg) | not measured (position-only file) | | |")
    lines.append("")
    if repeated:
        ap = np.array([p["AP_mm"] for p in repeated])
        rp = np.array([p["RP_mm"] for p in repeated])
        lines += [f"ISO 9283 over the {len(repeated)} poses measured more than once: pose accuracy AP mean "
                  f"{ap.mean():.4f} mm (max {ap.max():.4f}), pose repeatability RP mean {rp.mean():.4f} mm "
                  f"(max {rp.max():.4f}).", ""]
    else:
        lines += ["No pose was measured more than once: ISO 9283 repeatability (RP) needs repeated poses.", ""]
    text = "\n".join(lines)
    if args.out is not None:
        out = Path(args.out)
        atomic_write_text(out / "evaluation.csv", rows_to_csv(rows))
        atomic_write_text(out / "iso9283.csv", rows_to_csv(poses))
        atomic_write_text(out / "evaluation.md", text)
    print(text)
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    ev = sub.add_parser(
        "evaluate",
        help="accuracy of poses measured after compensation, ISO 9283 AP and RP",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Compare measured poses with their targets (matched by point_id): position and orientation "
        "errors, and ISO 9283 pose accuracy (AP) and repeatability (RP) of poses measured more than once. "
        "Position-only measurements give the position figures only.",
        epilog="With an identified [base], evaluate also reads the targets in the other frame and warns when they "
        "fit there 10 times better (median position error).\n\n"
        "examples:\n  invcal evaluate --robot puma560 --identified id/identified.toml --frame base --targets "
        "targets.csv --measurements after.csv --out eval/\n"
        "  invcal evaluate --robot puma560 --frame instrument --targets targets.csv --measurements after.csv",
    )
    ev.add_argument("--robot", required=True, metavar="ROBOT",
                    help="the nominal robot: a robot file, a URDF (with --base-link / --tip-link) or a built-in name "
                         "(puma560); gives the joint count, units (qK_mm for a prismatic joint) and limits the files "
                         "are checked against")
    add_link_options(ev)
    ev.add_argument("--targets", required=True, metavar="TARGETS.csv",
                    help="desired poses with point_id (e.g. invcal compensate's input or output)")
    ev.add_argument("--measurements", required=True, metavar="VALIDATION.csv",
                    help="poses (or positions) measured after compensation, with the targets' point_id")
    ev.add_argument("--out", metavar="DIR", help="also write evaluation.csv, iso9283.csv, evaluation.md here")
    ev.add_argument("--identified", metavar="IDENTIFIED.toml", help="from invcal identify: its [base] maps "
                    "base-frame targets into the instrument frame (needed with --frame base)")
    ev.add_argument("--frame", choices=("base", "instrument"), default=None,
                    help=FRAME_HELP + "; without --identified: instrument")
    ev.set_defaults(func=_cmd_evaluate)
