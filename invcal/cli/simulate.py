"""``invcal simulate``: measurements of the simulated Puma 560 (CMM or laser tracker).

The simulator (:mod:`invcal.measure.simulation`) is the Puma 560 study's:
D-H geometric errors (Table 2), gravity compliance of joints 2 and 3, the
calibration area reached by the Puma's closed-form inverse kinematics. It
simulates that robot only: ``--robot`` names it (the default, ``puma560``, or
a robot file of the same model) and any other robot — another D-H robot, a
serial chain from a URDF or a placement-form file — is refused in one line.
"""

from __future__ import annotations

import argparse

import numpy as np

from .common import (
    UsageError,
    add_link_options,
    check_output_file,
    is_builtin_puma,
    real_number,
    robot_from_args,
    whole_number,
)


def _cmd_simulate(args) -> int:
    from ..measure.area import CalibrationArea
    from ..measure.datasets import parse_points, simulate_dataset
    from ..measure.measurements import write_measurements
    from ..measure.simulation import SimulationConfig
    from ..provenance import run_record, write_json

    out = check_output_file(args.out)
    _check_robot(args)
    sidecar = out.with_suffix(".json")
    if sidecar.exists():
        raise UsageError(f"--out {out}: its record {sidecar} exists; give a new name or remove it")
    try:
        parse_points(args.points)
    except ValueError as exc:
        raise UsageError(f"--points {args.points}: {exc}") from None
    config = SimulationConfig()
    if args.instrument == "tracker":
        from ..measure.simulation import tracker_setup

        # where the tracker stands and where the reflector sits: their own stream of the set-up seed
        setup_seed = args.seed if args.setup_seed is None else args.setup_seed
        config = tracker_setup(np.random.default_rng(np.random.SeedSequence([setup_seed, 7])), config)
    if args.geometric_only:
        if args.repeat > 1:
            raise UsageError("--repeat with --geometric-only: a noise-free robot measures every repetition "
                             "identically, so ISO 9283 repeatability is not defined; drop one of them")
        config = config.geometric_only()
    area = CalibrationArea(scale=args.scale)
    settings = {"points": args.points, "scale": args.scale, "area": area.to_dict(), "simulation": config.to_dict(),
                "repeat": args.repeat, "instrument": args.instrument, "setup_seed": args.setup_seed}
    if args.joints is not None:
        meas, dropped = _simulate_joints(args, config)
        settings.update(points=None, joints_file=str(args.joints))
    else:
        try:
            data = simulate_dataset(args.seed, config, area, args.points)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        meas, dropped = data.measurements, data.dropped
        if args.repeat > 1:
            meas = _repeat(data.robot, meas.q, meas.point_id, args.repeat, args.seed)
    if len(meas) == 0:
        raise UsageError(f"--scale {args.scale:g}: none of the {dropped} poses is reachable within the joint limits; "
                         "nothing written (the paper's area is --scale 1)" if args.joints is None else
                         f"{args.joints}: no row has joint values; nothing written")
    write_measurements(out, meas)
    write_json(sidecar, run_record("invcal simulate", args.seed, settings, rows=len(meas),
                                   dropped_unreachable=dropped, robot="puma560"))
    print(f"wrote {out} ({len(meas)} measurements, {dropped} unreachable dropped) and {sidecar}")
    return 0


def _check_robot(args) -> None:
    """Refuse, in one line, a robot the Puma 560 study simulator cannot simulate."""
    if args.robot == "puma560" and args.base_link is None and args.tip_link is None:
        return
    robot = robot_from_args(args.robot, args)
    if is_builtin_puma(robot):
        return
    from ..model.chain import SerialChain

    kind = (f"a serial chain of {robot.n} joints ({', '.join(sorted(set(robot.joint_types)))})"
            if isinstance(robot, SerialChain) else f"a {robot.n}-joint D-H robot other than the Puma 560")
    raise UsageError(f"--robot {args.robot}: {kind}; invcal simulate simulates the Puma 560 study robot only (its "
                     "D-H errors, gravity compliance and calibration area), so give --robot puma560")


def _repeat(robot, q, point_id, repeat, seed):
    """Each commanded pose moved to and measured ``repeat`` times (ISO 9283 style)."""
    from ..measure.measurements import Measurements

    rng = np.random.default_rng(np.random.SeedSequence([seed, 9283]))
    qq = np.repeat(q, repeat, axis=0)
    ids = tuple(pid for pid in point_id for _ in range(repeat))
    return Measurements(qq, robot.measure(qq, rng), ids, "simulation", robot.orientation)


def _simulate_joints(args, config):
    """Measurements of the simulated Puma 560 at the joint values of a CSV (e.g. invcal compensate's output)."""
    from ..measure.measurements import (
        MeasurementFileError,
        Measurements,
        read_joint_table,
    )
    from ..measure.simulation import SimulatedRobot
    from ..model.puma560 import puma560

    robot = puma560()
    q, ids = read_joint_table(args.joints, robot)
    sim = SimulatedRobot(config, robot)
    ok = np.all(np.isfinite(q), axis=1)
    if not ok.any():
        raise MeasurementFileError(f"{args.joints}: no row has joint values")
    q, ids = q[ok], tuple(i for i, k in zip(ids, ok) if k)
    if args.repeat > 1:
        return _repeat(sim, q, ids, args.repeat, args.seed), int((~ok).sum())
    rng = np.random.default_rng(args.seed)
    return Measurements(q, sim.measure(q, rng), ids, "simulation", sim.orientation), int((~ok).sum())


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    simulate = sub.add_parser(
        "simulate",
        help="simulate CMM or laser-tracker measurements of the Puma 560 in the paper's calibration area",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Simulate the paper's measurement campaign on the simulated true Puma 560 "
        "(Table 2 geometry, gravity compliance, transmission error, repeatability, CMM or tracker noise). "
        "Writes a measurement CSV and, beside it, a JSON file with the seed and every setting.",
        epilog="examples:\n  invcal simulate --out measurements.csv --seed 1\n"
        "  invcal simulate --out tracker.csv --instrument tracker --seed 1\n"
        "  invcal simulate --out random.csv --points random:500 --scale 2\n"
        "  invcal simulate --out after.csv --joints corrected.csv --repeat 5 --seed 2",
    )
    simulate.add_argument("--out", required=True, metavar="FILE.csv", help="measurement file to write")
    simulate.add_argument("--robot", default="puma560", metavar="ROBOT",
                          help="the simulated robot: puma560 (the default, and the only one the study simulator "
                               "models; a robot file of the same model is accepted, any other robot refused)")
    add_link_options(simulate)
    simulate.add_argument("--seed", type=whole_number(0), default=0, help="random seed (default 0)")
    simulate.add_argument("--points", default="grid", metavar="grid|random:N",
                          help="the 3x4x3x2x2x2 grid (default) or N random poses in the area")
    simulate.add_argument("--scale", type=real_number(positive=True, maximum=100.0), default=1.0,
                          help="scale of the calibration area (default 1; at most 100)")
    simulate.add_argument("--geometric-only", action="store_true",
                          help="true robot with Table 2 errors only: no compliance, transmission error or noise")
    simulate.add_argument("--joints", metavar="FILE.csv",
                          help="measure at the joint values q1_rad ... of this file (e.g. invcal compensate's "
                          "output) instead of the calibration area")
    simulate.add_argument("--repeat", type=whole_number(1), default=1,
                          help="move to and measure every pose this many times (ISO 9283 repeatability)")
    simulate.add_argument("--instrument", choices=("cmm", "tracker"), default="cmm",
                          help="cmm: full poses of a cube on the flange in the robot base frame (the paper's); "
                               "tracker: positions only of a reflector 50-150 mm off the flange, in the frame of a "
                               "tracker standing 2-4 m away at a random orientation (10 um + 6 um/m noise); the JSON "
                               "beside the file records the true set-up")
    simulate.add_argument("--setup-seed", type=whole_number(0), default=None,
                          help="tracker only: seed of the set-up (where the tracker stands, where the reflector "
                               "sits; default --seed); give the calibration's to measure again in the same set-up")
    simulate.set_defaults(func=_cmd_simulate)
