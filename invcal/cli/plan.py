"""``invcal plan``: which poses to measure, by optimal experimental design."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .common import (
    UsageError,
    add_link_options,
    check_output_file,
    real_number,
    robot_from_args,
    whole_number,
)

#: The instruments' noise per coordinate (mm), the default ``--noise-mm`` (the simulation's defaults).
NOISE_MM = {"cmm": 0.002, "tracker": 0.010}


def _candidates(args, robot, rng):
    """``(q (N, n), dropped, source)``: the candidate joint sets, inside the joint limits."""
    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    if args.candidates_file is not None:
        from ..measure.measurements import MeasurementFileError, read_joint_table

        try:
            q, _ = read_joint_table(args.candidates_file, robot)
        except MeasurementFileError as exc:
            raise UsageError(str(exc)) from None
        ok = np.all(np.isfinite(q), axis=1) & np.all((q >= lower) & (q <= upper), axis=1)
        return q[ok], int((~ok).sum()), str(args.candidates_file)
    count = args.candidates
    if args.around is not None:
        try:
            centre = np.array([float(v) for v in args.around.split(",")])
        except ValueError:
            raise UsageError(f"--around {args.around}: not {robot.n} comma-separated joint values (rad; mm for a "
                             "prismatic joint)") from None
        if centre.size != robot.n:
            raise UsageError(f"--around: {centre.size} values given, the robot has {robot.n} joints")
        span = np.where(np.asarray(robot.joint_units) == "mm", args.span_deg, np.radians(args.span_deg))
        q = centre + rng.uniform(-1.0, 1.0, (count, robot.n)) * span
        ok = np.all((q >= lower) & (q <= upper), axis=1)
        return q[ok], int((~ok).sum()), f"{count} random within ±{args.span_deg:g}° of --around"
    finite = np.isfinite(lower) & np.isfinite(upper)
    lo, hi = np.where(finite, lower, -np.pi), np.where(finite, upper, np.pi)
    return rng.uniform(lo, hi, (count, robot.n)), 0, f"{count} random within the joint limits"


def _summary(model, q, information, w, free, noise_mm, scale, prior_precision, H):
    """Predicted parameter SDs (their units), mean predicted position SD over the region (mm) and O1-O4 of
    the poses ``q`` whose unit-free information matrices are ``information`` ``(K, p, p)``; ``H`` ``(N, 3, p)``
    the region's unit-free position Jacobians."""
    from ..identify.identifiability import identifiability

    M = information.sum(axis=0) / noise_mm**2
    if prior_precision is not None:
        M = M + prior_precision
    try:
        C = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        C = np.full(M.shape, np.inf)
    sd = np.sqrt(np.clip(np.diag(C), 0.0, None)) * scale
    position_var = np.einsum("nij,jk,nik->n", H, C, H)  # trace(H C Hᵀ) per region pose
    ident = identifiability(model, q, w, free=free, frames=True)
    return sd, {"position_sd_mean_mm": float(np.mean(np.sqrt(np.clip(position_var, 0.0, None)))),
                "O1": ident.O1, "O2": ident.O2, "O3": ident.O3, "O4": ident.O4,
                "condition_number": ident.condition_number}


def _cmd_plan(args) -> int:
    from ..fileio import atomic_write_text, rows_to_csv
    from ..identify.design import exact_design, information_matrices
    from ..identify.identifiability import parameter_scales, select_free
    from ..identify.identification import PoseWeights
    from ..measure.measurements import joint_column_names
    from ..provenance import run_record, write_json
    from .identify import free_choice, prior_choice

    out = check_output_file(args.out)
    sidecar = out.with_suffix(".json")
    if sidecar.exists():
        raise UsageError(f"--out {out}: its record {sidecar} exists; give a new name or remove it")
    if args.candidates_file is not None and args.around is not None:
        raise UsageError("--candidates-file and --around are two sources of candidates; give one")
    robot = robot_from_args(args.robot, args)
    model = robot.with_hayati() if hasattr(robot, "with_hayati") else robot
    rng = np.random.default_rng(args.seed)
    q, dropped, source = _candidates(args, model, rng)
    if len(q) < args.poses:
        raise UsageError(f"{len(q)} candidates ({dropped} dropped outside the joint limits) for --poses {args.poses}:"
                         " give more candidates")
    w = (np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]) if args.instrument == "tracker"
         else PoseWeights(args.balance).diagonal())
    names = model.error_names(True)
    selection = select_free(model, q, w, frames=True)
    free = selection.free.copy()
    chosen = free_choice(args.free, names)
    if chosen is not None:
        free &= chosen
    p = int(free.sum())
    noise = NOISE_MM[args.instrument] if args.noise_mm is None else args.noise_mm
    scale = parameter_scales(model, True)[free]
    prior_sd = prior_choice(args, names) if (args.prior is not None or args.prior_mm is not None
                                             or args.prior_deg is not None) else None
    prior_precision = None
    if prior_sd is not None:
        sd_scaled = np.asarray(prior_sd, float)[free] / scale
        prior_precision = np.diag(np.where(np.isfinite(sd_scaled), 1.0 / sd_scaled**2, 0.0))
    if prior_precision is None and args.poses < p:
        raise UsageError(f"--poses {args.poses}: fewer poses than the {p} free parameters can identify without a "
                         "prior; give more poses or a --prior")
    print(f"invcal plan: {len(q)} candidates ({source}; {dropped} dropped), {p} free parameters, criterion "
          f"{args.criterion} ...", file=sys.stderr, flush=True)
    Ms = information_matrices(model, q, w, frames=True, free=free)
    H = model.identification_jacobian(q, frames=True)[:, :3][:, :, free] * scale  # unit-free: δ = S x
    R = np.einsum("nij,nik->jk", H, H) / len(q) if args.criterion == "I" else None
    # the design's information per pose is M_i / σ²; K poses and a prior: K Σ w_i M_i / σ² + P
    prior_design = None if prior_precision is None else prior_precision * noise**2 / args.poses
    plan = exact_design(Ms, args.poses, args.criterion, R=R, prior=prior_design)
    picked = q[plan.selected]
    report = {}
    for label, index in (("plan", plan.selected), ("random", rng.choice(len(q), args.poses, replace=False))):
        sd, stats = _summary(model, q[index], Ms[index], w, free, noise, scale, prior_precision, H)
        report[label] = {**stats, "parameter_sd": dict(zip([n for n, f in zip(names, free) if f], map(float, sd)))}
    rows = [dict(zip(joint_column_names(model.joint_units), map(float, row))) for row in picked]
    atomic_write_text(out, rows_to_csv(rows))
    relaxed = plan.relaxed
    write_json(sidecar, run_record("invcal plan", args.seed, {
        "robot": str(args.robot), "poses": args.poses, "candidates": source, "candidates_kept": int(len(q)),
        "dropped": dropped, "criterion": args.criterion, "instrument": args.instrument, "noise_mm": noise,
        "balance_mm_per_rad": args.balance, "free": [n for n, f in zip(names, free) if f],
        "prior": None if prior_sd is None else "given"},
        design={"status": plan.status, "value": float(plan.value), "value_rounded": float(plan.value_rounded),
                "swaps": int(plan.swaps), "seconds": float(plan.seconds),
                "relaxation": {"status": relaxed.status, "solver": relaxed.solver, "value": float(relaxed.value),
                               "gap": float(relaxed.gap), "seconds": float(relaxed.seconds)}},
        predicted=report))
    for label in ("plan", "random"):
        r = report[label]
        print(f"  {label:6s}: mean predicted position SD {r['position_sd_mean_mm']:.4g} mm over the candidates; "
              f"O1 {r['O1']:.3g}, O2 {r['O2']:.3g}, O3 {r['O3']:.3g}, O4 {r['O4']:.3g}", file=sys.stderr)
    print(f"{plan.status}: {args.poses} poses of {len(q)} (relaxation {relaxed.status}, gap {relaxed.gap:.2g}; "
          f"{plan.swaps} exchanges, {plan.seconds:.1f} s); wrote {out} and {sidecar}")
    return 0


def register(sub) -> None:
    """Add ``invcal plan``."""
    plan = sub.add_parser(
        "plan",
        help="choose the poses to measure for calibration (optimal experimental design)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Pick --poses joint sets from candidates (random within the joint limits, within ±S° of a "
        "centre pose, or read from a file) that maximise the information about the identifiable parameters: the "
        "convex relaxation over the candidates' weights (cvxpy), rounded to K poses and improved by exchanges "
        "that never lower the criterion. D: log det of the information; A: the mean parameter variance (scaled); "
        "I: the mean predicted position variance over the candidates. The free parameters are those `invcal "
        "identify` would free from the candidates, in the same scaling and weights. Writes OUT (joint columns "
        "q1_rad ..., qK_mm for prismatic joints: ready for `invcal simulate --joints` and the controller) and "
        "OUT.json (the design, O1-O4, predicted parameter SDs and position accuracy for the plan and for K random "
        "candidates).",
        epilog="exit statuses:\n  0    planned; the files written\n  2    bad input (one line on stderr, nothing "
        "written)\n  130  interrupted (nothing written)\n\nexample:\n  invcal plan puma560 --poses 30 "
        "--candidates 5000 --out poses.csv",
    )
    plan.add_argument("robot", metavar="ROBOT", help="robot file (TOML or URDF) or built-in name")
    plan.add_argument("--poses", type=whole_number(1), required=True, metavar="K", help="poses to pick")
    plan.add_argument("--candidates", type=whole_number(1), default=2000, metavar="N",
                      help="random candidates to draw (default 2000)")
    plan.add_argument("--candidates-file", default=None, metavar="Q.csv",
                      help="candidates from a CSV with joint columns q1_rad ... (rows outside the limits dropped)")
    plan.add_argument("--around", default=None, metavar="Q1,...,Qn",
                      help="draw the candidates around this pose (rad; mm for prismatic joints)")
    plan.add_argument("--span-deg", type=real_number(positive=True), default=30.0, metavar="S",
                      help="with --around: ±S degrees per joint (±S mm for prismatic joints; default 30)")
    plan.add_argument("--criterion", choices=("D", "A", "I"), default="D", help="design criterion (default D)")
    plan.add_argument("--instrument", choices=("cmm", "tracker"), default="cmm",
                      help="cmm: full poses; tracker: positions only (default cmm)")
    plan.add_argument("--balance", type=real_number(minimum=0.0, maximum=1e6), default=500.0, metavar="L",
                      help="orientation weight L (mm/rad) of a CMM pose error, as invcal identify (default 500)")
    plan.add_argument("--noise-mm", type=real_number(positive=True), default=None, metavar="S",
                      help="measurement noise per coordinate (default: cmm 0.002, tracker 0.010)")
    plan.add_argument("--free", nargs="+", metavar="WHAT", default=None,
                      help="parameters to plan for, as invcal identify --free (default all identifiable)")
    plan.add_argument("--prior-mm", type=real_number(positive=True), default=None, metavar="S",
                      help="prior SD of the length errors (mm)")
    plan.add_argument("--prior-deg", type=real_number(positive=True), default=None, metavar="S",
                      help="prior SD of the angle errors (deg)")
    plan.add_argument("--prior", default=None, metavar="FILE", help="prior SDs, CSV parameter, sd")
    plan.add_argument("--seed", type=whole_number(0), default=0, help="random seed (default 0)")
    plan.add_argument("--out", required=True, metavar="POSES.csv", help="output CSV (and its .json record)")
    add_link_options(plan)
    plan.set_defaults(func=_cmd_plan, no_prior=False)
