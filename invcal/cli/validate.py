"""``invcal validate``: an identified model's prediction of held-out measurements."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .common import UsageError, add_link_options, check_output_dir


def _cmd_validate(args) -> int:
    from ..evaluate.validation import validation_rows, validation_summary
    from ..fileio import atomic_write_text, rows_to_csv
    from ..measure.measurements import read_measurements
    from ..model.robotfile import load_robot
    from ..provenance import write_json

    out = check_output_dir(args.out) if args.out is not None else None
    if args.base_link is not None or args.tip_link is not None:
        robot = load_robot(args.identified, base_link=args.base_link, tip_link=args.tip_link)
    else:
        robot = load_robot(args.identified)
    meas = read_measurements(args.measurements, robot)
    if getattr(meas, "marker", ()) and robot.marker_names:
        unknown = [m for m in dict.fromkeys(meas.marker) if m not in robot.marker_names]
        if unknown:  # a marker the identification never saw: nothing to predict it with, the rest still counts
            keep = np.array([m in robot.marker_names for m in meas.marker])
            if not keep.any():
                raise UsageError(f"{args.measurements}: none of its markers ({', '.join(unknown)}) is in "
                                 f"{args.identified} ({', '.join(robot.marker_names)})")
            print(f"invcal: warning: skipped {int((~keep).sum())} rows of markers {args.identified} does not have: "
                  f"{', '.join(unknown)}", file=sys.stderr)
            meas = meas.subset(keep)
    summary = validation_summary(robot, meas)
    summary["identified"] = str(args.identified)
    summary["measurements"] = str(args.measurements)
    rows = validation_rows(robot, meas)
    width = max(len(m) for m in summary["by_marker"])
    lines = [f"{'':{width}}  {'points':>6}  {'RMS mm':>9}  {'mean mm':>9}  {'max mm':>9}"]
    for name, s in list(summary["by_marker"].items()) + [("all", summary)]:
        lines.append(f"{name:{width}}  {s['n_points']:6d}  {s['position_rms_mm']:9.4f}  {s['position_mean_mm']:9.4f}  "
                     f"{s['position_max_mm']:9.4f}")
    if "orientation_rms_deg" in summary:
        lines.append(f"orientation: RMS {summary['orientation_rms_deg']:.4f} deg, mean "
                     f"{summary['orientation_mean_deg']:.4f}, max {summary['orientation_max_deg']:.4f}")
    print("\n".join(lines))
    if out is not None:
        atomic_write_text(out / "points.csv", rows_to_csv(rows))
        write_json(out / "summary.json", summary)
        print(f"wrote points.csv, summary.json in {out}")
    return 0


def register(sub) -> None:
    """Add ``invcal validate``."""
    val = sub.add_parser(
        "validate",
        help="predict held-out measurements with an identified model (no refitting)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="The identified model (base, chain, tool or markers as identified) predicts each held-out "
        "measurement at its commanded joints; prints the position errors' RMS, mean and max in total and per "
        "marker (and orientation where measured). Nothing is refitted or re-registered: an instrument moved "
        "since the identification shows as a large error. With --out, writes DIR/points.csv (one row per point: "
        "measured, predicted, difference) and DIR/summary.json.",
        epilog="exit statuses:\n  0    validated\n  2    bad input (files, a marker the model has not, the "
        "joint count); one line on stderr, nothing written\n  130  interrupted\n\n"
        "example:\n  invcal validate id/identified.toml session2.csv --out val/",
    )
    val.add_argument("identified", metavar="IDENTIFIED", help="identified robot file (identify's OUT/identified.toml)")
    val.add_argument("measurements", metavar="MEAS.csv", help="held-out measurement file (same columns as identify's)")
    val.add_argument("--out", default=None, metavar="DIR", help="write points.csv and summary.json here")
    add_link_options(val)
    val.set_defaults(func=_cmd_validate)
