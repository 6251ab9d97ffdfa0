"""``invcal identify``: kinematic identification from a measurement file."""

from __future__ import annotations

import argparse
import sys

from .common import UsageError, check_output_dir, real_number

#: The files a successful identification writes, in this order.
FILES = ("identified.toml", "parameters.csv", "residuals.csv", "report.md")


def _cmd_identify(args) -> int:
    from ..fileio import atomic_write_text, rows_to_csv
    from ..identify.identification import PoseWeights, identify
    from ..identify.report import (
        parameter_rows,
        report_markdown,
        residual_rows,
        summary_numbers,
    )
    from ..measure.measurements import read_measurements
    from ..model.builtin import resolve_robot
    from ..model.robotfile import robot_to_toml

    out = check_output_dir(args.out)  # before any work: a file, or a folder that cannot be written
    robot = resolve_robot(args.robot)
    meas = read_measurements(args.measurements, robot)
    model = robot if args.no_hayati else robot.with_hayati()
    weights = PoseWeights(args.balance)
    frames = not args.no_frames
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
    result = identify(model, meas, weights, method=args.method, frames=frames, tool=args.tool,
                      progress=lambda line: print(line, file=sys.stderr, flush=True))
    report = report_markdown(result, result.identifiability, args.robot, args.measurements, weights)
    if not result.success:
        atomic_write_text(out / "report.md", report)
        stale = [name for name in FILES[:-1] if (out / name).exists()]
        print(f"invcal: identification failed: {result.status} after {result.iterations} iterations"
              + (f" ({result.message})" if result.message else "")
              + f"; only {out / 'report.md'} was written (it says why)"
              + (f"; the {', '.join(stale)} already in {out} are from an earlier run" if stale else ""),
              file=sys.stderr)
        return 1
    texts = {
        "identified.toml": robot_to_toml(result.robot.renamed(f"{robot.name or 'robot'}_identified")),
        "parameters.csv": rows_to_csv(parameter_rows(result, result.free)),
        "residuals.csv": rows_to_csv(residual_rows(result, meas.point_id)),
        "report.md": report,
    }
    for name, text in texts.items():
        atomic_write_text(out / name, text)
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
          + f"; {summary_numbers(result)}; wrote {', '.join(texts)} in {out}")
    return 0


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
    ident.add_argument("robot", metavar="ROBOT", help="robot file (TOML) or built-in name")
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
    ident.set_defaults(func=_cmd_identify)
