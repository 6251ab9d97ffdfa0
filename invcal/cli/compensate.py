"""``invcal fit`` and ``invcal compensate``: corrected joint values for desired poses."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..compensate.base import STATUS_MEANINGS
from ..errors import EXIT_INPUT, EXIT_OK, EXIT_PARTIAL
from .common import (
    FRAME_HELP,
    UsageError,
    add_link_options,
    check_output_file,
    is_builtin_puma,
    load_identified,
    real_number,
    require_frame,
    robot_from_args,
    whole_number,
)

#: ``--method`` of compensate, each with what it does.
METHOD_HELP = {
    "kinematic": "the identified model's own inverse (kinematic calibration)",
    "optimisation": "per-point optimisation on the identified model (batched Levenberg-Marquardt)",
    "newton": "Newton-Raphson iterations with the nominal Jacobian",
    "hopfield": "the Hopfield network (regularised least squares) with the nominal Jacobian",
    "pisigma": "the fitted pi-sigma network (needs --compensator)",
    "hybrid": "kinematic calibration plus the fitted network's remainder (needs --compensator)",
}
METHOD_CHOICES = tuple(METHOD_HELP)


def _cmd_fit(args) -> int:
    from ..compensate.workflow import fit_compensator, save_compensator
    from ..measure.measurements import read_measurements

    check_output_file(args.out)
    robot = robot_from_args(args.robot, args)
    identified = load_identified(args.identified, robot, args.robot)
    meas = read_measurements(args.measurements, robot)
    doc = fit_compensator(args.method, robot, identified, args.identified, meas, training=args.training,
                          epochs=args.epochs, seed=args.seed, ridge=args.ridge)
    save_compensator(doc, args.out)
    print(f"fitted {args.method} on {doc['rows_used']} rows ({doc['rows_dropped']} without a converged target); "
          f"wrote {args.out}")
    return EXIT_OK


def _cmd_compensate(args) -> int:
    from ..compensate.base import SUCCESS_STATUSES
    from ..compensate.workflow import (
        LEARNING,
        check_distinct_ids,
        compensate_targets,
        compensated_rows,
        compensator,
        load_compensator,
        to_instrument,
    )
    from ..fileio import atomic_write_text, rows_to_csv
    from ..measure.measurements import joint_column_names, read_pose_table
    from ..model.chain import SerialChain

    check_output_file(args.out)
    if args.method in LEARNING and args.compensator is None:
        raise UsageError(f"--method {args.method} needs --compensator FILE (from invcal fit {args.method})")
    if args.method not in LEARNING and args.compensator is not None:
        raise UsageError(f"--compensator {args.compensator}: a fitted network is for --method pisigma and hybrid, "
                         f"not {args.method}")
    robot = robot_from_args(args.robot, args)
    if isinstance(robot, SerialChain) and args.config is not None:
        raise UsageError(f"--config {args.config}: the branches of the Puma 560's closed-form inverse kinematics; "
                         f"--robot {args.robot} is a serial chain of {robot.n} joints without one, so drop --config "
                         "and give the controller's joint values in the targets")
    config = "RIGHT-ABOVE-UP" if args.config is None else args.config
    identified = load_identified(args.identified, robot, args.robot)
    frame = require_frame(args.frame, identified, args.identified)
    network = None
    if args.compensator is not None:
        network = load_compensator(args.compensator, args.method, args.identified, robot.n, robot.joint_units)
    targets = read_pose_table(args.targets, robot, joints="optional", kind="targets")
    check_distinct_ids(targets)
    T_world = to_instrument(targets.T, frame, identified)  # the identified model's world: the instrument's
    valid = None
    from ..model.puma560 import CONFIGS

    if config not in CONFIGS:
        raise UsageError(f"--config {config!r}: one of {', '.join(CONFIGS)}")
    if targets.q is None:
        if not is_builtin_puma(robot):
            columns = joint_column_names(robot.joint_units)
            raise UsageError(f"{targets.path}, column {columns[0]}: missing; nominal inverse kinematics is built in "
                             f"for the Puma 560 only, not for --robot {args.robot}, so give the controller's joint "
                             f"values {columns[0]} ... {columns[-1]}")
        from ..model.puma560 import puma560_ik

        # the controller's nominal IK of the flange: the targets are poses of the identified tool (the
        # measured point or frame), in the robot base frame
        T_base = np.linalg.inv(identified.base) @ T_world if identified.has_frames else T_world
        T_flange = T_base @ np.linalg.inv(identified.tool) if identified.has_frames else T_base
        q0, valid = puma560_ik(T_flange, config=config)
    else:
        q0 = targets.q
        if config != "RIGHT-ABOVE-UP":
            print(f"invcal: note: --config {config} is not used: {targets.path} gives the nominal joints",
                  file=sys.stderr)
    comp = compensator(args.method, robot, identified, network, balance=args.balance, lam=args.lam,
                       iterations=args.iterations)
    result = compensate_targets(comp, identified, T_world, np.nan_to_num(q0), targets.point_id, valid,
                                balance_mm_per_rad=args.balance)
    result.T_desired = targets.T  # written back as given, in their frame
    if identified.tool_point:
        # identified from positions of a point: the end frame's orientation about the last link is not known
        result.predicted[:, 3:] = np.nan
        print(f"invcal: note: {args.identified} has a tool point (identified from positions only): the targets' "
              "positions are compensated; their orientations are met only up to the last link's rotation, which "
              "positions of one point cannot identify (predicted_orientation_deg is left empty)", file=sys.stderr)
    if valid is not None:
        result.q[~valid] = np.nan
        result.q_nominal[~valid] = np.nan
    rows = compensated_rows(result)
    atomic_write_text(args.out, rows_to_csv(rows))
    counts = {k: int(v) for k, v in zip(*np.unique(result.status, return_counts=True))}
    print(f"compensated {len(rows)} targets ({', '.join(f'{v} {k}' for k, v in counts.items())}); wrote {args.out}")
    failed = int((~np.isin(result.status, SUCCESS_STATUSES)).sum())
    if failed:
        kinds = ", ".join(f"{v} {k}" for k, v in counts.items() if k not in SUCCESS_STATUSES)
        print(f"invcal: {failed} of {len(rows)} targets not compensated ({kinds}; see the status column and "
              f"'invcal compensate --help'); exit status {EXIT_PARTIAL}", file=sys.stderr)
        return EXIT_PARTIAL
    return EXIT_OK


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    fit = sub.add_parser(
        "fit",
        help="fit a learning compensator (pisigma, hybrid) on measurements",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Compute the measurement-based optimisation correction of every measured row with the "
        "identified model and train the pi-sigma networks on them (hybrid: on what the identified model's own "
        "correction leaves). Saves JSON (format invcal.compensator/1), no pickle.",
        epilog="example:\n  invcal fit hybrid --robot puma560 --identified id/identified.toml "
        "--measurements m.csv --out hybrid.json",
    )
    fit.add_argument("method", choices=("pisigma", "hybrid"), metavar="METHOD",
                     help="pisigma: networks from nominal joints to corrections; hybrid: the same on what the "
                          "identified model's own correction leaves")
    fit.add_argument("--robot", required=True, metavar="ROBOT",
                     help="the nominal robot: a robot file, a URDF (with --base-link / --tip-link) or a built-in name "
                          "(puma560)")
    add_link_options(fit)
    fit.add_argument("--identified", required=True, metavar="IDENTIFIED.toml", help="from invcal identify")
    fit.add_argument("--measurements", required=True, metavar="M.csv",
                     help="measured full poses (with qw, qx, qy, qz) at commanded joints q1_rad ... (qK_mm for a "
                          "prismatic joint K)")
    fit.add_argument("--out", required=True, metavar="FILE.json", help="the compensator file to write (must not "
                     "exist)")
    fit.add_argument("--training", choices=("lm", "lms"), default="lm",
                     help="Levenberg-Marquardt (default) or the paper's LMS")
    fit.add_argument("--epochs", type=whole_number(1), default=None, help="LM iterations (200) or LMS epochs (5000)")
    fit.add_argument("--seed", type=whole_number(0), default=0, help="initial weights (default 0)")
    fit.add_argument("--ridge", type=real_number(minimum=0.0), default=None,
                     help="weight decay of the LM training (default 0.1 for pisigma, 0.3 for hybrid; keeps the "
                     "network smooth between calibration poses, which a grid samples only twice per orientation angle)")
    fit.set_defaults(func=_cmd_fit)

    comp = sub.add_parser(
        "compensate",
        help="corrected joint values for desired poses",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read desired poses of the tool (the identified [tool]: the measured point or frame; the "
        "flange without one) as x_mm, y_mm, z_mm, qw, qx, qy, qz in the robot base frame (--frame base, the "
        "identified [base] maps them into the instrument's) or in the instrument frame (--frame instrument), and "
        "the controller's nominal joint values (q1_rad ...; qK_mm for a prismatic joint K; for the built-in Puma "
        "560 they may be left out and come from its inverse kinematics in --config); write each row again with the "
        "corrected q1_rad ..., dq1_rad ... (qK_mm, dqK_mm for a prismatic joint), the residual the identified model "
        "predicts, and a status. A row that could not be compensated keeps its nominal joint values and says why "
        "in its status. The robot may be any serial chain (a URDF with --base-link / --tip-link, a placement-form "
        "robot file); a redundant one (more than six joints) gets the least-norm correction, a prismatic joint's "
        "mm counting as 1/500 rad.",
        epilog="row statuses:\n" + "\n".join(f"  {k}: {v}" for k, v in STATUS_MEANINGS.items())
        + f"\n\nexit status {EXIT_OK} when every target was compensated, {EXIT_PARTIAL} when some were not (the "
        f"file is written, those rows say why), {EXIT_INPUT} for bad input (nothing written).\n\n"
        "examples:\n  invcal compensate --robot puma560 --identified id/identified.toml --method "
        "optimisation --frame instrument --targets targets.csv --out corrected.csv\n"
        "  invcal compensate --robot puma560 --identified id/identified.toml --method kinematic --frame base "
        "--targets base_targets.csv --out corrected.csv",
    )
    comp.add_argument("--robot", required=True, metavar="ROBOT",
                      help="the nominal robot (the controller's model): a robot file, a URDF (with --base-link / "
                           "--tip-link) or a built-in name (puma560)")
    add_link_options(comp)
    comp.add_argument("--identified", required=True, metavar="IDENTIFIED.toml",
                      help="the identified robot from invcal identify (OUT/identified.toml)")
    comp.add_argument("--method", required=True, choices=METHOD_CHOICES, metavar="METHOD",
                      help="; ".join(f"{k}: {v}" for k, v in METHOD_HELP.items()))
    comp.add_argument("--compensator", metavar="FILE.json", help="the fitted network from invcal fit (pisigma, "
                      "hybrid only)")
    comp.add_argument("--targets", required=True, metavar="TARGETS.csv",
                      help="desired poses: x_mm, y_mm, z_mm, qw, qx, qy, qz [, point_id] [, q1_rad ...]")
    comp.add_argument("--out", required=True, metavar="CORRECTED.csv", help="the CSV to write (must not exist)")
    comp.add_argument("--config", default=None, metavar="BRANCH",
                      help="Puma 560 only, when the targets have no joint columns: the branch of its nominal "
                           "inverse kinematics (default RIGHT-ABOVE-UP; LEFT/RIGHT, ABOVE/BELOW, UP/DOWN); refused "
                           "for a serial chain")
    comp.add_argument("--frame", choices=("base", "instrument"), default=None, help=FRAME_HELP)
    comp.add_argument("--balance", type=real_number(minimum=0.0), default=500.0, metavar="L",
                      help="pose weight Q = diag(1,1,1,L^2,L^2,L^2), L in mm/rad (default 500: 1 mrad weighs as "
                           "much as 0.5 mm)")
    comp.add_argument("--lambda", dest="lam", type=real_number(minimum=0.0), default=0.0, metavar="LAMBDA",
                      help="Hopfield only: regularisation Λ of the joint correction (default 0, the paper's)")
    comp.add_argument("--iterations", type=whole_number(1), default=None, metavar="K",
                      help="Newton-Raphson (default 2) / Hopfield (default 1) iterations")
    comp.set_defaults(func=_cmd_compensate)
