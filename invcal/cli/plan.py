"""``invcal plan``: which poses to measure, by optimal experimental design."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..measure.simulation import SimulationConfig
from .common import (
    UsageError,
    add_link_options,
    check_output_file,
    real_number,
    robot_from_args,
    whole_number,
)

#: The range (m) at which the tracker's default noise is taken: its 6 µm/m term counts 2.5 m.
TRACKER_RANGE_M = 2.5
#: The instruments' noise per coordinate (mm), the default ``--noise-mm``: the simulation's defaults, the
#: tracker's ``tracker_sigma_mm + tracker_sigma_mm_per_m * range`` at :data:`TRACKER_RANGE_M`.
NOISE_MM = {"cmm": SimulationConfig.cmm_position_sigma_mm,
            "tracker": SimulationConfig.tracker_sigma_mm + SimulationConfig.tracker_sigma_mm_per_m * TRACKER_RANGE_M}

#: The joint-limit box is inset by this share of each joint's range at both ends: no candidate on a limit,
#: where a controller's soft limit may refuse it.
LIMIT_INSET = 0.01
_INSET_TEXT = f"{100 * LIMIT_INSET:g} %"

#: ``--solver``: cvxpy's conic solvers that handle both the D criterion's ``log_det`` (a PSD and exponential
#: cones) and the A and I criteria's ``matrix_frac`` (a PSD cone). Whether one is installed is checked at run time.
SOLVERS = ("CLARABEL", "SCS", "MOSEK", "COPT")
DEFAULT_SOLVER = "CLARABEL"


def _tool_offset(text):
    """``--tool-mm X,Y,Z``: three finite numbers (mm)."""
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        values = np.array([])
    if values.size != 3 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers X,Y,Z (mm), got {text!r}")
    return values


_tool_offset.__name__ = "X,Y,Z"


def _check_solver(name):
    """Refuse a ``--solver`` cvxpy does not have installed (before any work)."""
    import cvxpy as cp

    installed = set(cp.installed_solvers())
    if name not in installed:
        here = [s for s in SOLVERS if s in installed]
        raise UsageError(f"--solver {name}: not installed with cvxpy here (installed and able to solve the design: "
                         f"{', '.join(here) or 'none'}); install it or choose one of those")


def _planning_model(args, model):
    """The model the plan is made on: the robot's, with the tool point (a tracker's reflector) or frame offset.

    A tracker measures a point on the tool: ``invcal identify`` identifies its position (the reflector's offset
    from the flange), so the plan does too (``tool_point``); where it sits decides which errors are identifiable
    (a point on the last axis cannot see that axis's direction), so the plan needs it.
    """
    tool = np.array(model.tool, float)
    if args.tool_mm is not None:
        tool[:3, 3] = args.tool_mm  # the robot's tool rotation (the identity without a [tool]) is kept
    elif args.instrument == "tracker" and not np.any(tool[:3, 3]):
        raise UsageError(f"--instrument tracker: {args.robot} has no tool offset, and the reflector's offset from "
                         "the flange is needed (invcal identify identifies it, and where it sits decides which "
                         "errors can be identified): give --tool-mm X,Y,Z (mm, in flange coordinates, e.g. from "
                         "the fixture drawing)")
    if args.instrument == "tracker":
        return model.with_frames(model.base, tool, tool_point=True)
    if args.tool_mm is None:
        return model
    return model.with_frames(model.base, tool, tool_point=False)


def _candidates(args, robot, rng):
    """``(q (N, n), region (M, n), dropped, source, region_text)``: the candidates, inside the joint limits, and
    the region's sample over which the I criterion and the predicted position accuracy are averaged."""
    from ..identify.design import candidate_poses

    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    if args.candidates_file is not None:
        from ..measure.measurements import MeasurementFileError, read_joint_table

        try:
            q, _ = read_joint_table(args.candidates_file, robot)
        except MeasurementFileError as exc:
            raise UsageError(str(exc)) from None
        ok = np.all(np.isfinite(q), axis=1) & np.all((q >= lower) & (q <= upper), axis=1)
        return (q[ok], q[ok], int((~ok).sum()), str(args.candidates_file),
                f"the {int(ok.sum())} candidates of {args.candidates_file}")
    finite = np.isfinite(lower) & np.isfinite(upper)
    lo, hi = np.where(finite, lower, -np.pi), np.where(finite, upper, np.pi)
    inset = LIMIT_INSET * (hi - lo)
    lo, hi = lo + inset, hi - inset
    box = f"the joint limits inset by {_INSET_TEXT} of their range at both ends"
    if args.around is not None:
        try:
            centre = np.array([float(v) for v in args.around.split(",")])
        except ValueError:
            raise UsageError(f"--around {args.around}: not {robot.n} comma-separated joint values (rad; mm for a "
                             "prismatic joint)") from None
        if centre.size != robot.n:
            raise UsageError(f"--around: {centre.size} values given, the robot has {robot.n} joints")
        if np.any(centre < lower) or np.any(centre > upper):
            bad = int(np.flatnonzero((centre < lower) | (centre > upper))[0])
            raise UsageError(f"--around: joint {bad + 1} value {centre[bad]:g} is outside its limits "
                             f"[{lower[bad]:g}, {upper[bad]:g}]")
        span = np.where(np.asarray(robot.joint_units) == "mm", args.span_deg, np.radians(args.span_deg))
        lo, hi = np.maximum(centre - span, np.minimum(lo, centre)), np.minimum(centre + span, np.maximum(hi, centre))
        source = f"{args.candidates} within ±{args.span_deg:g}° of --around, clipped to {box}"
        where = f"the ±{args.span_deg:g}° box"
    else:
        source = f"{args.candidates} within {box}"
        where = "the box"
    q, n_uniform = candidate_poses(lo, hi, args.candidates, rng)
    return (q, q[:n_uniform], 0, source + f": {n_uniform} uniform, {len(q) - n_uniform} on the box's three levels",
            f"the {n_uniform} uniform candidates of {where}")


def _summary(model, q, information, w, free, noise_mm, scale, prior_precision, H):
    """Predicted parameter SDs (their units), the predicted position accuracy over the region (mm) and O1-O4 of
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
    position_var = np.clip(np.einsum("nij,jk,nik->n", H, C, H), 0.0, None)  # trace(H C Hᵀ) per region pose, mm²
    ident = identifiability(model, q, w, free=free, frames=True)
    return sd, {"position_rms_mm": float(np.sqrt(np.mean(position_var))),
                "position_sd_mean_mm": float(np.mean(np.sqrt(position_var))),
                "position_sd_max_mm": float(np.sqrt(np.max(position_var))),
                "O1": ident.O1, "O2": ident.O2, "O3": ident.O3, "O4": ident.O4,
                "condition_number": ident.condition_number}


def _unit(name):
    """A parameter's unit, the suffix of its name (``da1_mm``: mm, ``dalpha1_rad``: rad)."""
    return name.rsplit("_", 1)[-1]


def _sd_by_unit(names, sd):
    """``{"parameter_sd_mm": {...}, "parameter_sd_rad": {...}}``: the SDs in each parameter's own unit."""
    out = {}
    for name, value in zip(names, sd):
        out.setdefault(f"parameter_sd_{_unit(name)}", {})[name] = float(value)
    return out


def _sd_table(names, plan_sd, random_sd, k):
    """The predicted parameter SDs as stderr lines: name, unit (mm or deg), plan, K random poses."""
    width = max(len("parameter"), *(len(n.rsplit("_", 1)[0]) for n in names))
    lines = [f"  predicted parameter SDs (1 sigma, from the noise): plan and {k} random poses of the region",
             f"    {'parameter':{width}s}  unit  {'plan':>9s}  {'random':>9s}"]
    for name, a, b in zip(names, plan_sd, random_sd):
        unit = _unit(name)
        if unit == "rad":
            a, b, unit = np.degrees(a), np.degrees(b), "deg"
        lines.append(f"    {name.rsplit('_', 1)[0]:{width}s}  {unit:4s}  {a:9.3g}  {b:9.3g}")
    return lines


def _cmd_plan(args) -> int:
    from ..fileio import atomic_write_text, rows_to_csv
    from ..identify.design import (
        exact_design,
        information_matrices,
        region_jacobians,
        region_weight,
    )
    from ..identify.identifiability import (
        measurable_errors,
        parameter_scales,
        select_free,
    )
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
    _check_solver(args.solver)
    robot = robot_from_args(args.robot, args)
    model = robot.with_hayati() if hasattr(robot, "with_hayati") else robot
    model = _planning_model(args, model)
    rng = np.random.default_rng(args.seed)
    q, region, dropped, source, region_text = _candidates(args, model, rng)
    if args.candidates_file is None and len(region) < args.poses:
        raise UsageError(f"--candidates {args.candidates}: {len(region)} of them are uniform in the region (half "
                         "of the generated candidates are, or more; the others sit on the box's three levels), fewer than "
                         f"the --poses {args.poses} random poses of the region the plan is compared with; give at "
                         f"least 2K = {2 * args.poses} candidates")
    if len(q) < args.poses:
        raise UsageError(f"{len(q)} candidates ({dropped} dropped outside the joint limits) for --poses {args.poses}:"
                         " give more candidates")
    w = (np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]) if args.instrument == "tracker"
         else PoseWeights(args.balance).diagonal())
    names = model.error_names(True)
    chosen = free_choice(args.free, names)
    prior_sd = prior_choice(args, names) if (args.prior is not None or args.prior_mm is not None
                                             or args.prior_deg is not None) else None
    allowed = measurable_errors(model, True, tool_point=args.instrument == "tracker")  # as invcal identify
    selection = select_free(model, q, w, frames=True, allowed=allowed)
    free = selection.free.copy()
    if chosen is not None:
        free &= chosen
    p = int(free.sum())
    free_names = [n for n, f in zip(names, free) if f]
    noise = NOISE_MM[args.instrument] if args.noise_mm is None else args.noise_mm
    scale = parameter_scales(model, True)[free]
    prior_precision = None
    if prior_sd is not None:
        sd_scaled = np.asarray(prior_sd, float)[free] / scale
        prior_precision = np.diag(np.where(np.isfinite(sd_scaled), 1.0 / sd_scaled**2, 0.0))
    rows = 3 if args.instrument == "tracker" else 6  # measured coordinates per pose
    if prior_precision is None and args.poses * rows < p:
        raise UsageError(f"--poses {args.poses}: {args.poses} poses of {rows} measured coordinates cannot determine "
                         f"the {p} free parameters without a prior; give at least {-(-p // rows)} poses or a --prior")
    print(f"invcal plan: {len(q)} candidates ({source}; {dropped} dropped), {p} free parameters, criterion "
          f"{args.criterion}, solver {args.solver} ...", file=sys.stderr, flush=True)
    Ms = information_matrices(model, q, w, frames=True, free=free)
    H = region_jacobians(model, region, frames=True, free=free)  # unit-free: δ = S x
    R = region_weight(H) if args.criterion == "I" else None
    # the design's information per pose is M_i / σ²; K poses and a prior: K Σ w_i M_i / σ² + P
    prior_design = None if prior_precision is None else prior_precision * noise**2 / args.poses
    try:
        plan = exact_design(Ms, args.poses, args.criterion, R=R, prior=prior_design, solver=args.solver)
    except ValueError as exc:  # the poses' ranks cannot reach the free parameters' count (checked before any solve)
        raise UsageError(f"--poses {args.poses}: {exc}") from None
    picked = q[plan.selected]
    report, sds = {}, {}
    # region is q's first rows (the uniform candidates, or all of a file's): its indices are q's
    for label, index in (("plan", plan.selected), ("random", rng.choice(len(region), args.poses, replace=False))):
        sd, stats = _summary(model, q[index], Ms[index], w, free, noise, scale, prior_precision, H)
        sds[label] = sd
        report[label] = {**stats, **_sd_by_unit(free_names, sd)}
    report["region"] = region_text
    rows = [dict(zip(joint_column_names(model.joint_units), map(float, row))) for row in picked]
    relaxed = plan.relaxed
    record = run_record("invcal plan", args.seed, {
        "robot": str(args.robot), "poses": args.poses, "candidates": source, "candidates_kept": int(len(q)),
        "dropped": dropped, "criterion": args.criterion, "solver": args.solver, "instrument": args.instrument,
        "noise_mm": noise, "balance_mm_per_rad": args.balance,
        "tool_mm": [float(v) for v in model.tool[:3, 3]], "tool_point": bool(model.tool_point),
        "free": free_names, "prior": None if prior_sd is None else "given"},
        design={"status": plan.status, "value": float(plan.value), "value_rounded": float(plan.value_rounded),
                "swaps": int(plan.swaps), "seconds": float(plan.seconds),
                "relaxation": {"status": relaxed.status, "solver": relaxed.solver, "value": float(relaxed.value),
                               "kiefer_wolfowitz_gap_absolute": float(relaxed.gap),
                               "kiefer_wolfowitz_gap_relative": float(relaxed.relative_gap),
                               "seconds": float(relaxed.seconds)}},
        predicted=report)
    atomic_write_text(out, rows_to_csv(rows))
    try:
        write_json(sidecar, record)
    except BaseException:  # Ctrl-C (or a failed write) between the two files: nothing half-written
        out.unlink(missing_ok=True)
        raise
    for label in ("plan", "random"):
        r = report[label]
        print(f"  {label:6s}: predicted position error {r['position_rms_mm']:.4g} mm RMS over the region "
              f"({region_text}); O1 {r['O1']:.3g}, O2 {r['O2']:.3g}, O3 {r['O3']:.3g}, O4 {r['O4']:.3g}",
              file=sys.stderr)
    print("\n".join(_sd_table(free_names, sds["plan"], sds["random"], args.poses)), file=sys.stderr)
    print(f"{plan.status}: {args.poses} poses of {len(q)} (relaxation {relaxed.status}, relative Kiefer-Wolfowitz "
          f"gap {relaxed.relative_gap:.2g}; {plan.swaps} exchanges, {plan.seconds:.1f} s); wrote {out} and {sidecar}")
    return 0


def register(sub) -> None:
    """Add ``invcal plan``."""
    cmm, tracker = NOISE_MM["cmm"], NOISE_MM["tracker"]
    plan = sub.add_parser(
        "plan",
        help="choose the poses to measure for calibration (optimal experimental design)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Pick --poses joint sets from candidates (random within the joint limits, within ±S° of a "
        "centre pose, or read from a file) that maximise the information about the identifiable parameters: the "
        "convex relaxation over the candidates' weights (cvxpy), rounded to K poses and improved by exchanges "
        "that never lower the criterion. D: log det of the information; A: the mean parameter variance (scaled); "
        "I (default): the mean predicted position variance over the region (the uniform candidates, or every "
        f"candidate of a file). Generated candidates: half uniform in the box (the joint limits inset by "
        f"{_INSET_TEXT} of their range at both ends, or ±S° of --around within them), half with each joint at the "
        "box's lower end, middle or upper end, where optimal designs put their poses. The free parameters are "
        "those `invcal identify` would free, in the same scaling and weights; with a tracker they include the "
        "reflector's position, so the plan needs its nominal offset (--tool-mm, or the robot file's [tool]). "
        "Writes OUT (joint columns q1_rad ..., qK_mm for prismatic joints: ready for `invcal simulate --joints` and "
        "the controller) and OUT.json (the design with the relaxation's absolute and relative Kiefer-Wolfowitz "
        "gaps, O1-O4, predicted parameter SDs in each parameter's unit, and the predicted position error over the "
        "region, RMS and mean of the SDs, for the plan and for K random poses of the region); stderr shows the "
        "same, angles in degrees.",
        epilog="safety: the poses are NOT checked for collisions (with the robot itself, its cell, the fixture\n"
        "or the floor), cable wrap, or the instrument's line of sight and measuring volume: check every\n"
        "pose (e.g. in the controller's simulation, at low speed) before running them on the robot.\n\n"
        "exit statuses:\n  0    planned; the files written\n  2    bad input (one line on stderr, nothing "
        "written; checked before any design work)\n  130  interrupted (nothing written)\n\nexamples:\n"
        "  invcal plan puma560 --poses 30 --candidates 5000 --out poses.csv\n"
        "  invcal plan puma560 --poses 30 --instrument tracker --tool-mm 60,0,25 --out poses.csv",
    )
    plan.add_argument("robot", metavar="ROBOT", help="robot file (TOML or URDF) or built-in name")
    plan.add_argument("--poses", type=whole_number(1), required=True, metavar="K", help="poses to pick")
    plan.add_argument("--candidates", type=whole_number(1), default=2000, metavar="N",
                      help="random candidates to draw (default 2000; at least 2K: half are uniform in the region, "
                      "and K of those are the random poses the plan is compared with)")
    plan.add_argument("--candidates-file", default=None, metavar="Q.csv",
                      help="candidates from a CSV with joint columns q1_rad ... (rows outside the limits dropped)")
    plan.add_argument("--around", default=None, metavar="Q1,...,Qn",
                      help="draw the candidates around this pose (rad; mm for prismatic joints)")
    plan.add_argument("--span-deg", type=real_number(positive=True), default=30.0, metavar="S",
                      help="with --around: ±S degrees per joint (±S mm for prismatic joints; default 30)")
    plan.add_argument("--criterion", choices=("D", "A", "I"), default="I",
                      help="design criterion (default I: the position accuracy over the region)")
    plan.add_argument("--solver", type=str.upper, choices=SOLVERS, default=DEFAULT_SOLVER, metavar="NAME",
                      help=f"cvxpy solver of the relaxation: {', '.join(SOLVERS)} (default {DEFAULT_SOLVER}; "
                      "must be installed)")
    plan.add_argument("--instrument", choices=("cmm", "tracker"), default="cmm",
                      help="cmm: full poses; tracker: positions only of a reflector (default cmm)")
    plan.add_argument("--tool-mm", type=_tool_offset, default=None, metavar="X,Y,Z",
                      help="nominal offset of the tool point (a tracker's reflector) or the CMM's tool frame from "
                      "the flange, in flange coordinates (mm, e.g. from the fixture drawing; default the robot "
                      "file's [tool]); required with --instrument tracker unless the robot has one")
    plan.add_argument("--balance", type=real_number(minimum=0.0, maximum=1e6), default=500.0, metavar="L",
                      help="orientation weight L (mm/rad) of a CMM pose error, as invcal identify (default 500)")
    plan.add_argument("--noise-mm", type=real_number(positive=True), default=None, metavar="S",
                      help=f"measurement noise per coordinate (mm; default: cmm {cmm:g}; tracker {tracker:g} = "
                      f"{SimulationConfig.tracker_sigma_mm:g} mm + {SimulationConfig.tracker_sigma_mm_per_m:g} "
                      f"mm/m of range at {TRACKER_RANGE_M:g} m: the simulation's instruments)")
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
