"""Beyond the paper: which poses to measure, and how many (optimal design against random poses and the grid).

For each instrument, a CMM (full poses, 10 µm and 0.1 mrad of noise) and a
laser tracker (positions only, 10 µm + 6 µm/m, base and reflector
unknown), three ways of choosing ``K`` calibration poses are compared, for
``K`` from 10 to 200:

* ``planned``: :func:`invcal.identify.design.exact_design` with the I
  criterion (the mean predicted position variance over the region), from
  :data:`CANDIDATES` candidates drawn by
  :func:`invcal.identify.design.candidate_poses` (half uniform, half on the
  box's three levels), computed once per instrument and ``K`` from the
  nominal robot only, as a user would before measuring;
* ``random``: ``K`` poses drawn uniformly in the region;
* ``levels``: ``K`` of the candidates' three-level rows, at random: how much
  of the planned design's gain is the box's faces and corners alone;
* ``grid``: ``K`` of the paper's 288 grid poses, drawn without replacement.

The random, level and grid designs are drawn afresh for each robot. The
region is the joint box that the paper's 288 grid poses span; the grid
fills only a correlated part of it (its poses are a Cartesian grid mapped
through the inverse kinematics), so on held-out poses uniform in the box
the grid is scored partly outside its own distribution. Each
design is measured on :data:`SEEDS` simulated robots (random geometric
errors, :func:`invcal.measure.robot_draws.drawn_config`, nothing
unmodelled: what is left is the measurement noise carried into the model),
identified with :func:`invcal.identify.identification.identify` (base and
tool frames included), and scored by the position RMS error over held-out
poses drawn uniformly in the region (noise-free, so it is the model's error
alone). The CMM's identification weighs orientation by
:data:`BALANCE_MM_PER_RAD` = its noise ratio (0.01 mm / 0.1 mrad), the
statistically efficient weight, and the design uses the same weights.

Outputs: ``planning.csv`` (per instrument, design, K and robot: success,
held-out RMS and maximum, and the RMS the design's information predicts),
``planning_summary.csv`` (per instrument, design and K: mean over the
seeds with its 95 % t-interval), ``planning_designs.csv`` (the relaxation's
status and Kiefer-Wolfowitz gap, the exchange's gain, per instrument and
K), ``planning_reach.csv`` (per instrument and robot: how many planned, level
and grid poses reach what 100 random poses reach, from power laws fitted
over ``K >= 20``, measured and predicted), ``planning_poses.csv`` (every
design's joint values, per robot where drawn per robot, and the held-out
poses: ``instrument`` ``held_out``), ``planning.png`` and ``planning.json``.
The ``criterion_*`` columns of ``planning_designs.csv`` are the I criterion
``-trace(R M⁻¹)`` of the ``K`` poses (per mm² of noise, unit-free
parameters), the ``relaxation_gap*`` ones per unit of design weight.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..identify.design import (
    candidate_poses,
    criterion_value,
    exact_design,
    information_matrices,
    kiefer_wolfowitz_gap,
    region_matrix,
)
from ..identify.identifiability import select_free
from ..identify.identification import PoseWeights, identify
from ..measure.area import CalibrationArea
from ..measure.measurements import joint_column_names
from ..measure.robot_draws import drawn_config
from ..measure.simulation import SimulatedRobot, SimulationConfig, tracker_setup
from ..model.pose import position_error_mm
from ..model.puma560 import puma560
from .common import parallel_map, write_record, write_rows
from .stats import paired, t_interval

INSTRUMENTS = ("cmm", "tracker")
DESIGNS = ("planned", "random", "levels", "grid")
POSES = (10, 20, 30, 50, 100, 200)
POSES_QUICK = (10, 30, 100)
SEEDS, SEEDS_QUICK = 5, 2
CANDIDATES, CANDIDATES_QUICK = 1000, 300
HELD_OUT, HELD_OUT_QUICK = 500, 200
#: Poses drawn afresh in the region, against which the relaxation's optimality is checked (not candidates).
FRESH, FRESH_QUICK = 10000, 2000
#: The CMM's noise in this study (the issue's 10 µm; orientation 0.1 mrad, the simulation's default ratio).
CMM_SIGMA_MM, CMM_SIGMA_RAD = 0.010, 1.0e-4
BALANCE_MM_PER_RAD = CMM_SIGMA_MM / CMM_SIGMA_RAD
#: The number of random poses whose accuracy the planned poses are asked to reach.
REFERENCE_RANDOM = 100
#: The reflector offset the tracker's plan assumes: the set-up's, rounded to this (a drawing's accuracy).
REFLECTOR_ROUNDING_MM = 10.0


@lru_cache(maxsize=1)
def region_box():
    """``(lower, upper)`` ``(6,)`` rad: the joint box spanned by the paper's 288 grid poses, and the grid's joints.

    Cached (the grid's inverse kinematics run once per process); the arrays are read-only."""
    area = CalibrationArea()
    q, valid = area.commanded_joints(area.poses_from_offsets(area.grid_offsets()))
    q = q[valid]
    out = q.min(axis=0), q.max(axis=0), q
    for a in out:
        a.flags.writeable = False
    return out


def _setup(seed):
    """The tracker set-up of the study (one fixture and one tracker place for every robot)."""
    return tracker_setup(np.random.default_rng(np.random.SeedSequence([seed, 16, 0])))


def truth_config(instrument, seed, repeat):
    """The simulated robot ``repeat`` of the study's ``seed``: drawn geometric errors, the instrument's noise."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 16, 1, repeat]))
    config = drawn_config(rng).geometric_only()
    if instrument == "cmm":
        return config.replace(cmm_position_sigma_mm=CMM_SIGMA_MM, cmm_orientation_sigma_rad=CMM_SIGMA_RAD)
    setup = _setup(seed)
    return config.replace(instrument="tracker", base_position_mm=setup.base_position_mm,
                          base_rotvec_rad=setup.base_rotvec_rad, tool_position_mm=setup.tool_position_mm,
                          tool_rotvec_rad=(0.0, 0.0, 0.0), tracker_sigma_mm=SimulationConfig.tracker_sigma_mm,
                          tracker_sigma_mm_per_m=SimulationConfig.tracker_sigma_mm_per_m)


def planning_model(instrument, seed):
    """``(model, weights_diag, noise_mm)``: what the planner knows (the nominal robot, the instrument)."""
    model = puma560().with_hayati()
    if instrument == "cmm":
        return model, PoseWeights(BALANCE_MM_PER_RAD).diagonal(), CMM_SIGMA_MM
    reflector = np.round(np.asarray(_setup(seed).tool_position_mm) / REFLECTOR_ROUNDING_MM) * REFLECTOR_ROUNDING_MM
    tool = np.eye(4)
    tool[:3, 3] = reflector
    distance_m = np.linalg.norm(_setup(seed).base_position_mm) / 1000.0
    noise = SimulationConfig.tracker_sigma_mm + SimulationConfig.tracker_sigma_mm_per_m * distance_m
    return model.with_frames(None, tool, tool_point=True), np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]), noise


def plan_designs(instrument, seed, quick):
    """The planned designs of one instrument, and what the other designs and the predictions need.

    Returns
    -------
    dict
        ``planned``: ``{K: q (K, 6)}``; ``levels``: the candidates' three-level rows ``(L, 6)`` (rad);
        ``free`` ``(L,)`` bool and ``R`` ``(p, p)`` (:func:`invcal.identify.design.region_matrix`, over the
        uniform candidates); ``rows``: ``planning_designs.csv``'s rows.
    """
    lower, upper, _ = region_box()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 16, 2, INSTRUMENTS.index(instrument)]))
    q, n_uniform = candidate_poses(lower, upper, CANDIDATES_QUICK if quick else CANDIDATES, rng)
    region = q[:n_uniform]
    model, w, noise = planning_model(instrument, seed)
    free = select_free(model, q, w, frames=True).free
    Ms = information_matrices(model, q, w, frames=True, free=free)
    R = region_matrix(model, region, frames=True, free=free)
    fresh = np.random.default_rng(np.random.SeedSequence([seed, 16, 5, INSTRUMENTS.index(instrument)])).uniform(
        lower, upper, (FRESH_QUICK if quick else FRESH, len(lower)))
    M_fresh = information_matrices(model, fresh, w, frames=True, free=free)
    planned, rows, relaxed, seconds = {}, [], None, {}
    for K in (POSES_QUICK if quick else POSES):
        plan = exact_design(Ms, K, "I", R=R, relaxed=relaxed)
        if relaxed is None:  # against fresh poses of the region too: is the relaxation optimal over the region?
            gap_region = kiefer_wolfowitz_gap(np.concatenate([Ms, M_fresh]), np.concatenate(
                [plan.relaxed.weights, np.zeros(len(fresh))]), "I", R)
        relaxed = plan.relaxed  # the relaxation does not depend on K: solved once
        planned[K] = q[plan.selected]
        seconds[K] = float(plan.seconds)
        solved = relaxed.status == "optimal"
        rows.append({"instrument": instrument, "poses": K, "candidates": len(q), "free_parameters": int(free.sum()),
                     "relaxation_status": relaxed.status, "relaxation_solver": relaxed.solver,
                     "relaxation_gap": float(relaxed.gap), "relaxation_gap_relative": float(relaxed.relative_gap),
                     "criterion_rounded": float(plan.value_rounded), "criterion_exchanged": float(plan.value),
                     "exchange_status": plan.status, "swaps": int(plan.swaps),
                     "relaxed_bound_rms_mm": _relaxed_bound(Ms, relaxed.weights, K, R, noise, relaxed.gap)
                     if solved else float("nan"),
                     "fresh_region_poses": len(fresh), "relaxation_gap_region": float(gap_region),
                     "relaxation_gap_region_relative": float(gap_region / max(abs(relaxed.value), 1e-300)),
                     "relaxed_bound_region_rms_mm": _relaxed_bound(Ms, relaxed.weights, K, R, noise, gap_region)
                     if solved else float("nan")})
    return {"planned": planned, "levels": q[n_uniform:], "free": free, "R": R, "rows": rows, "seconds": seconds}


def _relaxed_bound(Ms, weights, K, R, noise, gap):
    """A lower bound (mm) on the predicted RMS of every ``K``-pose design: the relaxation's, scaled to ``K``.

    The relaxation maximises ``f(w) = -trace(R M(w)⁻¹)`` over all weights on the simplex, ``K`` distinct
    poses (weights ``1/K``) among them, whose predicted mean square is ``noise² · (-f(w_K)) / K``. ``f`` being
    concave, the Kiefer-Wolfowitz ``gap`` of the relaxation's weights over a pose set bounds ``f* - f(w)``
    on that set, so ``noise · sqrt((-f(w) - gap) / K)`` bounds every ``K`` poses from it (0 when the gap is
    as large as the value: a trivial bound).
    """
    value = criterion_value(np.einsum("n,nij->ij", weights, Ms), "I", R)
    if not np.isfinite(value):
        return float("inf")
    return float(noise * np.sqrt(max(-value - gap, 0.0) / K))


def design_poses(instrument, seed, robot, design, K, planned, levels):
    """The ``K`` poses ``(K, 6)`` (rad) of ``design`` for simulated robot ``robot``: random, level and grid
    designs are drawn afresh for every robot (their spread from draw to draw is part of their result)."""
    if design == "planned":
        return planned[K]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 16, 6, robot, DESIGNS.index(design), K,
                                                        INSTRUMENTS.index(instrument)]))
    lower, upper, grid = region_box()
    if design == "random":
        return rng.uniform(lower, upper, (K, len(lower)))
    pool = levels if design == "levels" else grid
    return pool[rng.choice(len(pool), K, replace=False)]


def predicted_rms(instrument, seed, q, free, R) -> float:
    """The RMS position error over the region (mm) that the design ``q`` predicts: ``σ sqrt(trace(R M⁻¹))``."""
    model, w, noise = planning_model(instrument, seed)
    value = criterion_value(information_matrices(model, q, w, frames=True, free=free).sum(axis=0), "I", R)
    return float(noise * np.sqrt(-value)) if np.isfinite(value) else float("inf")


def run_identification(instrument, seed, robot, design, K, planned, levels, free, R, held_out):
    """One design measured and identified on one simulated robot: ``(planning.csv row, poses (K, 6))``."""
    q = design_poses(instrument, seed, robot, design, K, planned, levels)
    sim = SimulatedRobot(truth_config(instrument, seed, robot))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 16, 3, robot, DESIGNS.index(design), K,
                                                        INSTRUMENTS.index(instrument)]))
    model = puma560().with_hayati()
    weights = PoseWeights(BALANCE_MM_PER_RAD) if instrument == "cmm" else PoseWeights()
    res = identify(model, sim.measurements(q, rng), weights, frames=True)
    err = position_error_mm(sim.measured_frame(held_out), res.robot.fk(held_out))
    ok = bool(res.success)
    return {"instrument": instrument, "design": design, "poses": K, "seed": seed, "robot": robot,
            "success": ok, "status": res.status,
            "heldout_rms_mm": float(np.sqrt(np.mean(err**2))) if ok else float("nan"),
            "heldout_max_mm": float(err.max()) if ok else float("nan"),
            "predicted_rms_mm": predicted_rms(instrument, seed, q, free, R)}, q


def compute(out, seed=1996, quick=False, workers=None):
    out = Path(out)
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    plans = parallel_map(plan_designs, [(i, seed, quick) for i in INSTRUMENTS], workers)
    lower, upper, _ = region_box()
    held_out = np.random.default_rng(np.random.SeedSequence([seed, 16, 4])).uniform(
        lower, upper, (HELD_OUT_QUICK if quick else HELD_OUT, len(lower)))
    robots = range(SEEDS_QUICK if quick else SEEDS)
    jobs, design_rows = [], []
    for instrument, plan in zip(INSTRUMENTS, plans):
        design_rows += plan["rows"]
        jobs += [(instrument, seed, r, design, K, plan["planned"], plan["levels"], plan["free"], plan["R"], held_out)
                 for design in DESIGNS for K in plan["planned"] for r in robots]
    results = parallel_map(run_identification, jobs, workers)
    rows = [row for row, _ in results]
    pose_rows = [_pose_row("held_out", "", 0, "", k, q) for k, q in enumerate(held_out)]
    for row, qd in results:
        if row["design"] != "planned" or row["robot"] == 0:  # a planned design is the same for every robot
            robot = "" if row["design"] == "planned" else row["robot"]
            pose_rows += [_pose_row(row["instrument"], row["design"], row["poses"], robot, k, q)
                          for k, q in enumerate(qd)]
    summary = summarise(rows)
    reach = reach_rows(rows)
    files = [write_rows(out / "planning.csv", rows), write_rows(out / "planning_summary.csv", summary),
             write_rows(out / "planning_designs.csv", design_rows), write_rows(out / "planning_reach.csv", reach),
             write_rows(out / "planning_poses.csv", pose_rows)]
    files.append(write_record(out, "planning", seed, {
        "quick": quick, "instruments": list(INSTRUMENTS), "designs": list(DESIGNS),
        "poses": list(POSES_QUICK if quick else POSES), "robots": len(robots),
        "candidates": CANDIDATES_QUICK if quick else CANDIDATES, "held_out": len(held_out),
        "criterion": "I", "cmm_sigma_mm": CMM_SIGMA_MM, "cmm_sigma_rad": CMM_SIGMA_RAD,
        "tracker_sigma_mm": SimulationConfig.tracker_sigma_mm,
        "tracker_sigma_mm_per_m": SimulationConfig.tracker_sigma_mm_per_m,
        "balance_mm_per_rad": BALANCE_MM_PER_RAD, "reference_random": REFERENCE_RANDOM,
        "reach_fit_min_poses": REACH_FIT_MIN_POSES,
        "region_lower_rad": lower.tolist(), "region_upper_rad": upper.tolist()},
        wall_time={"design_seconds": {i: {str(K): t for K, t in plan["seconds"].items()}
                                      for i, plan in zip(INSTRUMENTS, plans)}}))
    return files


def _pose_row(instrument, design, K, robot, index, q):
    return {"instrument": instrument, "design": design, "poses": K, "robot": robot, "index": index,
            **dict(zip(joint_column_names(("rad",) * len(q)), map(float, q)))}


def summarise(rows):
    """Per instrument, design and K: successes, mean held-out RMS with its 95 % t-interval over the robots, and
    the mean predicted RMS."""
    out = []
    keys = dict.fromkeys((r["instrument"], r["design"], r["poses"]) for r in rows)
    for instrument, design, K in keys:
        group = [r for r in rows if (r["instrument"], r["design"], r["poses"]) == (instrument, design, K)]
        v = np.array([r["heldout_rms_mm"] for r in group if r["success"]])
        m, lo, hi = t_interval(v) if v.size else (float("nan"),) * 3
        out.append({"instrument": instrument, "design": design, "poses": K, "robots": len(group),
                    "succeeded": int(v.size), "heldout_rms_mm": m, "heldout_rms_low_mm": lo,
                    "heldout_rms_high_mm": hi,
                    "predicted_rms_mm": float(np.mean([r["predicted_rms_mm"] for r in group]))})
    return out


#: The reach is read off power laws fitted over these K (below 20 the fit's slope is the few-pose regime's).
REACH_FIT_MIN_POSES = 20


def power_law(poses, rms):
    """``(c, b)`` of the least-squares fit ``log rms = log c + b log K``."""
    b, log_c = np.polyfit(np.log(np.asarray(poses, float)), np.log(np.asarray(rms, float)), 1)
    return float(np.exp(log_c)), float(b)


def reach_poses(poses, rms, target):
    """The ``K`` at which the power law fitted to ``rms(K)`` (``K >= REACH_FIT_MIN_POSES``) equals ``target``.

    NaN when the fit does not decrease with ``K``. The answer may lie outside the ``K`` fitted (an
    extrapolation: :func:`reach_rows` flags it).
    """
    poses, rms = np.asarray(poses, float), np.asarray(rms, float)
    keep = poses >= REACH_FIT_MIN_POSES
    c, b = power_law(poses[keep], rms[keep])
    if not b < 0:
        return float("nan")
    return float((target / c) ** (1.0 / b))


def _reach(rr, Ks, column):
    """``{design: K to reach}`` for one robot from ``rr[(design, K)]`` values (measured or predicted)."""
    fit = [K for K in Ks["random"] if K >= REACH_FIT_MIN_POSES]
    usable = len(fit) >= 2 and all(np.isfinite(rr[d, K]) and rr[d, K] > 0 for d in Ks for K in Ks[d])
    out = {f"random_fitted_at_reference_{column}_mm": float("nan")}
    if usable:
        c, b = power_law(fit, [rr["random", K] for K in fit])
        target = c * REFERENCE_RANDOM**b
        out[f"random_fitted_at_reference_{column}_mm"] = target
    for design in ("planned", "levels", "grid"):
        k = reach_poses(Ks[design], [rr[design, K] for K in Ks[design]], target) if usable else float("nan")
        out[f"{design}_poses_to_reach_{column}"] = k
        fitted = [K for K in Ks[design] if K >= REACH_FIT_MIN_POSES] or [np.nan]
        out[f"{design}_reach_{column}_extrapolated"] = bool(np.isfinite(k) and not min(fitted) <= k <= max(fitted))
    return out


def reach_rows(rows):
    """Per instrument and robot: the planned, level and grid poses that reach what 100 random poses reach.

    Read off power laws fitted per robot over ``K >= REACH_FIT_MIN_POSES``, the target being the random
    design's fit at ``K = REFERENCE_RANDOM`` (less noisy than its one measurement): once on the measured
    held-out RMS (``..._measured``), once on the designs' predicted RMS (``..._predicted``: no measurement
    noise, the expected value for these designs).
    """
    out = []
    for instrument in dict.fromkeys(r["instrument"] for r in rows):
        mine = [r for r in rows if r["instrument"] == instrument]
        for robot in dict.fromkeys(r["robot"] for r in mine):
            here = [r for r in mine if r["robot"] == robot]
            Ks = {d: sorted(r["poses"] for r in here if r["design"] == d) for d in DESIGNS}
            row = {"instrument": instrument, "robot": robot}
            for column, key in (("measured", "heldout_rms_mm"), ("predicted", "predicted_rms_mm")):
                row.update(_reach({(r["design"], r["poses"]): r[key] for r in here}, Ks, column))
            out.append(row)
    return out


def _geometric(values):
    """``(geometric mean, low, high)``: the back-transformed 95 % t-interval of the mean log."""
    return tuple(float(np.exp(v)) for v in t_interval(np.log(values)))


def _reach_text(reach, instrument, design, column):
    K = np.array([r[f"{design}_poses_to_reach_{column}"] for r in reach if r["instrument"] == instrument], float)
    extrapolated = sum(bool(r[f"{design}_reach_{column}_extrapolated"]) for r in reach
                       if r["instrument"] == instrument)
    if K.size < 2 or not np.all(np.isfinite(K)):
        return f"no fitted K on {int(np.sum(~np.isfinite(K)))} of {K.size} robots"
    m, lo, hi = _geometric(K)
    return (f"{m:.0f} (95 % interval {lo:.0f} to {hi:.0f}" +
            (f"; extrapolated beyond the K fitted on {extrapolated} of {K.size} robots" if extrapolated else "") + ")")


def findings(summary, rows, reach, designs) -> list:
    """REPORT.md's lines on planning, every number computed from the rows."""
    lines = []
    for instrument in dict.fromkeys(r["instrument"] for r in rows):
        mine = [r for r in rows if r["instrument"] == instrument]
        by = {(r["design"], r["poses"], r["robot"]): r["heldout_rms_mm"] for r in mine}
        robots = sorted(dict.fromkeys(r["robot"] for r in mine))
        if ("random", REFERENCE_RANDOM, robots[0]) not in by:
            continue
        label = "CMM (full poses)" if instrument == "cmm" else "laser tracker (positions only)"
        line = (f"- **{label}**: poses needed to reach the held-out accuracy of {REFERENCE_RANDOM} random poses "
                f"(geometric mean over {len(robots)} robots, power laws fitted per robot over K ≥ "
                f"{REACH_FIT_MIN_POSES}): planned {_reach_text(reach, instrument, 'planned', 'measured')} measured, "
                f"{_reach_text(reach, instrument, 'planned', 'predicted')} predicted; K at random among the "
                f"candidates' three-level rows {_reach_text(reach, instrument, 'levels', 'measured')} measured; the "
                f"paper's grid {_reach_text(reach, instrument, 'grid', 'measured')} measured.")
        verdict = ""
        if ("planned", 30, robots[0]) in by:
            a = [by["planned", 30, r] for r in robots]
            b = [by["random", REFERENCE_RANDOM, r] for r in robots]
            c = [by["random", 30, r] for r in robots]
            vs100, vs30 = paired(a, b), paired(a, c)
            line += (f" 30 planned poses: held-out RMS {np.mean(a) * 1e3:.2f} µm (mean) against "
                     f"{np.mean(b) * 1e3:.2f} µm for {REFERENCE_RANDOM} random poses (geometric-mean ratio "
                     f"{vs100['ratio']:.2f}, 95 % interval {vs100['ratio_low']:.2f} to {vs100['ratio_high']:.2f}; "
                     f"planned lower on {vs100['wins']} of {vs100['n']} robots) and {np.mean(c) * 1e3:.2f} µm for 30 "
                     f"random poses (ratio {vs30['ratio']:.2f}, {vs30['ratio_low']:.2f} to "
                     f"{vs30['ratio_high']:.2f}).")
            bound = [r for r in designs if r["instrument"] == instrument and r["poses"] == 30]
            ref = [r for r in summary if (r["instrument"], r["design"], r["poses"]) ==
                   (instrument, "random", REFERENCE_RANDOM)][0]
            solved = bool(bound) and bound[0]["relaxation_status"] == "optimal"
            if solved:
                line += (f" No 30 of the {bound[0]['candidates']} candidates can do better than the relaxation's "
                         f"bound, a predicted RMS of {bound[0]['relaxed_bound_rms_mm'] * 1e3:.2f} µm, nor 30 chosen "
                         f"among them and {bound[0]['fresh_region_poses']} other poses drawn in the region "
                         f"({bound[0]['relaxed_bound_region_rms_mm'] * 1e3:.2f} µm, from the relaxation's "
                         f"Kiefer-Wolfowitz gap against them), against {ref['predicted_rms_mm'] * 1e3:.2f} µm "
                         f"predicted for {REFERENCE_RANDOM} random poses (mean over the robots' draws).")
            if vs100["ratio_high"] < 1.0:
                verdict = (f"Target (30 planned poses at least as good as {REFERENCE_RANDOM} random): **met**, the "
                           "ratio's interval lies below 1.")
            elif solved and bound[0]["relaxed_bound_region_rms_mm"] > ref["predicted_rms_mm"]:
                verdict = (f"Target (30 planned poses at least as good as {REFERENCE_RANDOM} random): **not met**, "
                           f"and not reachable here in expectation: the bound for any 30 poses of the region is "
                           f"above what {REFERENCE_RANDOM} random poses are predicted to reach.")
            else:
                verdict = (f"Target (30 planned poses at least as good as {REFERENCE_RANDOM} random): **not shown**: "
                           "the ratio's interval includes 1.")
        lines.append(line + (" " + verdict if verdict else ""))
    pred = np.array([[r["predicted_rms_mm"], r["heldout_rms_mm"]] for r in summary
                     if np.isfinite(r["heldout_rms_mm"]) and np.isfinite(r["predicted_rms_mm"])])
    if pred.size:
        ratio = pred[:, 1] / pred[:, 0]
        lines.append(f"- The design's prediction against the measurement: held-out RMS / predicted RMS is "
                     f"{np.median(ratio):.2f} in the median over the {len(ratio)} instrument × design × K cells "
                     f"(range {ratio.min():.2f} to {ratio.max():.2f}; the prediction is the expected mean square "
                     "over the region, the measurement an RMS over a few robots).")
    return lines


def plot(out):
    import pandas as pd

    from .plotting import figure, legend_below, save

    out = Path(out)
    s = pd.read_csv(out / "planning_summary.csv")
    fig, axes = figure(1, 2, height_in=3.2, sharey=False)
    colours = {"planned": "#d62728", "random": "#1f77b4", "levels": "#ff7f0e", "grid": "#2ca02c"}
    for ax, instrument in zip(axes, INSTRUMENTS):
        part = s[s.instrument == instrument]
        for design in DESIGNS:
            d = part[part.design == design].sort_values("poses")
            ax.plot(d.poses, d.heldout_rms_mm * 1e3, "o-", color=colours[design], label=design, lw=1.2, ms=3)
            ax.fill_between(d.poses, d.heldout_rms_low_mm * 1e3, d.heldout_rms_high_mm * 1e3,
                            color=colours[design], alpha=0.15, lw=0)
            ax.plot(d.poses, d.predicted_rms_mm * 1e3, ":", color=colours[design], lw=1.0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("calibration poses K")
        ax.set_title("CMM, full poses" if instrument == "cmm" else "laser tracker, positions")
    axes[0].plot([], [], ":", color="0.3", lw=1.0, label="predicted (dotted)")
    axes[0].set_ylabel("held-out position RMS (µm)")
    rect = legend_below(fig, axes[0], ncol=5)
    return [save(fig, out / "planning.png", rect)]
