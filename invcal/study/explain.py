"""Evidence for each difference between our reproduction and the paper, run rather than argued.

``compute`` runs five small experiments on the simulated robot and writes
``explain.csv`` (long form: ``question, case, metric, value``; every metric
name carries its unit: ``_mm``, ``_deg``, ``_x`` for a scale factor,
``_fraction``, ``_count``) and ``explain.json``. ``explanation_lines`` turns
those numbers into REPORT.md's "Differences and causes" bullets and
``check_lines`` the "Checks" line; every comparative word in them (larger,
smaller, most of, consistent) is chosen by comparing numbers read from the
CSV files, none is fixed.

The questions (``QUESTIONS``):

1. ``before_effects``: Table 3's 'before' on the 100 test poses with each
   simulated effect alone on top of the geometric errors, every effect but
   one, and all of them (the last is the pipeline's 'before', exactly): which
   effect makes the mean and which the spread.
2. ``kinematic_residual``: the paper's D-H-only identification and kinematic
   calibration re-run on the same data set with one effect scaled
   (×0 removes it, ×1 is ours, ×2, ×3), and with all non-geometric effects
   scaled together; the scale at which the residual on the test poses would
   be the paper's 0.71 mm (and 1.10°), interpolated between runs, and the
   identification residual that scale gives (the paper's 0.50 mm).
3. ``lms_joints``: the paper's LMS network joint by joint: the test poses
   compensated with the ideal corrections (the optimisation targets) on
   every joint but one, whose correction comes from the LMS network; the
   network's training and test error and the lever (mm of flange motion per
   degree) of each joint.
4. ``table4_before_drift``: Table 4's 'before' on its 12 poses with a drift
   of the measuring frame of Table 4's length in many random directions.
5. ``table4_optimisation_sd``: the SD of the optimisation's Table 4 errors
   with Table 4's translation drift, with the Puma's specified
   repeatability alone, and with rotation drifts of the measuring frame that
   move the flange 1 mm on average.

Randomness: questions 4 and 5 draw from
``numpy.random.default_rng(numpy.random.SeedSequence([seed, K]))`` with a fixed
``K`` per question (``SEED_KEYS``). Questions 1 and 3 draw nothing. Question 2
draws the measurement noise of its re-measured identification poses
(``K = 62``), the same draws in every case, so that its cases differ only
in the effect scaled; its ×1 case therefore differs from the pipeline's
kinematic calibration only by the draws of a 2 µm, 5 µrad noise.

Units: mm and rad inside, degrees only in the ``_deg`` output columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..compensate.optimisation import KinematicCalibration
from ..compensate.regression import one_blas_thread
from ..evaluate.accuracy import evaluate
from ..identify.identification import PAPER_WEIGHTS, identify
from ..measure.simulation import SimulatedRobot
from ..model.pose import position_error_mm
from ..model.puma560 import puma560
from ..model.rotations import matrix_from_rotvec
from . import table4
from .common import write_record, write_rows
from .table3 import PAPER_TABLE3

#: Question names, in the order of the report's bullets.
QUESTIONS = ("before_effects", "kinematic_residual", "lms_joints", "table4_before_drift", "table4_optimisation_sd")
#: ``K`` of ``SeedSequence([seed, K])`` per question that draws random numbers.
SEED_KEYS = {"kinematic_residual": 62, "table4_before_drift": 64, "table4_optimisation_sd": 65}
#: The simulated effects beyond the geometric errors and the settings that carry each.
EFFECTS = {
    "registration": ("base_position_mm", "base_rotvec_rad"),
    "cube": ("tool_rotvec_rad", "tool_position_mm"),
    "compliance": ("joint_stiffness_Nm_per_rad",),
    "transmission": ("transmission_amplitude_rad",),
}
#: Question 2's scaled series (one effect, or every non-geometric effect together: ``"all"``) and the
#: scale factors of each (×1, the default simulation, is run once for all): ×3 for the effects whose ×2
#: stays far from the paper's residual, each identification costing about 0.4 s.
SERIES_SCALES = {"registration": (0.0, 2.0), "cube": (0.0, 2.0), "compliance": (0.0, 2.0, 3.0),
                 "transmission": (0.0, 2.0, 3.0), "all": (0.0, 2.0)}
QUICK_SERIES_SCALES = {"transmission": (0.0, 2.0), "all": (0.0, 2.0)}
SERIES = tuple(SERIES_SCALES)
#: Random drift directions (question 4), rotation axes and noise draws (question 5).
DIRECTIONS, QUICK_DIRECTIONS = 2000, 200
AXES, QUICK_AXES = 500, 50
DRAWS, QUICK_DRAWS = 500, 50
#: The mean flange displacement (mm) of question 5's rotation drifts.
ROTATION_DISPLACEMENT_MM = 1.0
#: The paper's Table 4 (mean, SD, max; mm) and Table 3 figures the questions compare against.
PAPER_TABLE4 = table4.PAPER_TABLE4
PAPER_IDENTIFICATION_AFTER_MM = 0.5033


# ----------------------------------------------------------------- helpers
def _stats(prefix, values, unit):
    """``{prefix_mean_unit, prefix_sd_unit, prefix_max_unit}`` (SD with ``ddof=1``, as Table 3's)."""
    v = np.asarray(values, dtype=float)
    return {f"{prefix}_mean_{unit}": float(v.mean()), f"{prefix}_sd_{unit}": float(v.std(ddof=1)),
            f"{prefix}_max_{unit}": float(v.max())}


def _error_stats(pos, ori):
    return {**_stats("position", pos, "mm"), **_stats("orientation", ori, "deg")}


def _rows(question, case, metrics):
    return [{"question": question, "case": case, "metric": k, "value": float(v)} for k, v in metrics.items()]


def with_effects(config, effects, scale=1.0):
    """``config`` with the settings of ``effects`` scaled by ``scale`` (0 removes them, 1 keeps them).

    Scaling multiplies the registration error (translation and rotation
    vector), the cube's misalignment and the transmission error's amplitude,
    and divides the joint stiffness (so the sag scales); the noise settings
    are left alone.
    """
    changes = {}
    for effect in effects:
        for name in EFFECTS[effect]:
            value = np.asarray(getattr(config, name), dtype=float)
            if name == "joint_stiffness_Nm_per_rad":
                with np.errstate(divide="ignore"):
                    value = np.where(np.isfinite(value), value / scale if scale > 0 else np.inf, np.inf)
            else:
                value = value * scale
            changes[name] = tuple(map(float, value))
    return config.replace(**changes)


def geometric_errors_only(config):
    """``config`` with every effect of ``EFFECTS`` removed, noise kept."""
    return with_effects(config, EFFECTS, 0.0)


def crossing(x, y, target):
    """Where the piecewise-linear curve ``y(x)`` (``x`` ascending) first reaches ``target``; NaN if never.

    Returns ``(x_at_target, x_below, x_above)``: the interpolated scale and the
    two runs that bracket it.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    for k in range(len(x) - 1):
        lo, hi = sorted((y[k], y[k + 1]))
        if lo <= target <= hi and y[k + 1] != y[k]:
            return float(x[k] + (target - y[k]) * (x[k + 1] - x[k]) / (y[k + 1] - y[k])), float(x[k]), float(x[k + 1])
    return float("nan"), float("nan"), float("nan")


# --------------------------------------------------------------- questions
def before_effects(cal):
    """Question 1: 'before' on the test poses with each effect alone, all but one, and all."""
    data = cal.data
    test = data.subsets.test
    T, q0 = data.desired[test], data.q_nominal[test]
    config = data.robot.config
    geometric = geometric_errors_only(config)
    cases = {"geometric_only": geometric}
    cases.update({f"geometric+{e}": geometric.replace(**{n: getattr(config, n) for n in EFFECTS[e]})
                  for e in EFFECTS})
    cases.update({f"all_but_{e}": with_effects(config, (e,), 0.0) for e in EFFECTS})
    cases["all"] = config
    rows = []
    for case, cfg in cases.items():
        robot = SimulatedRobot(cfg, data.robot.nominal)
        rows += _rows("before_effects", case, _error_stats(*evaluate(robot.measured_frame, T, q0)))
    return rows


def kinematic_residual(cal, seed, quick=False):
    """Question 2: the paper's D-H-only kinematic calibration with the non-geometric effects scaled.

    Every case measures the pipeline's identification poses once on its
    robot, with the same noise draws (``SeedSequence([seed, K])``, ``K`` of
    this question, fresh for each case), identifies the 24 D-H errors the
    paper's way and compensates the pipeline's test poses with the identified
    model; the errors are those on that case's true robot.
    """
    data = cal.data
    config = data.robot.config
    ident_idx, test = data.subsets.identification, data.subsets.test
    T, q0 = data.desired[test], data.q_nominal[test]
    q_ident = data.q_nominal[ident_idx]
    ids = [data.measurements.point_id[i] for i in ident_idx]
    plan = QUICK_SERIES_SCALES if quick else SERIES_SCALES
    runs = [("all", 1.0)] + [(s, x) for s, xs in plan.items() for x in xs]
    model = puma560().with_hayati()
    rows, results, free = [], {}, None
    for series, scale in runs:
        effects = tuple(EFFECTS) if series == "all" else (series,)
        robot = SimulatedRobot(with_effects(config, effects, scale), data.robot.nominal)
        rng = np.random.default_rng(np.random.SeedSequence([seed, SEED_KEYS["kinematic_residual"]]))
        meas = robot.measurements(q_ident, rng, point_id=ids, source=f"explain {series} x{scale:g}")
        # the convention's free set depends on the model and the poses, not on the measured values: the
        # first run's (the default robot's) holds for all, and passing it skips choosing it again
        result = identify(model, meas, PAPER_WEIGHTS, free=free)
        free = result.free if free is None else free
        if not result.success:
            raise RuntimeError(f"identification failed for {series} x{scale:g}: {result.status}")
        comp = KinematicCalibration(result.robot).compensate(T, q0)
        metrics = _error_stats(*evaluate(robot.measured_frame, T, comp.q))
        metrics["identification_position_mean_mm"] = float(position_error_mm(meas.T, result.robot.fk(q_ident)).mean())
        metrics["scale_x"] = scale
        results[(series, scale)] = metrics
        case = "default" if (series, scale) == ("all", 1.0) else f"{series}_x{scale:g}"
        rows += _rows("kinematic_residual", case, metrics)
    # the scale at which each series reaches the paper's residual, interpolated between its runs
    paper_pos, paper_ori = PAPER_TABLE3["kinematic_calibration"][0][0], PAPER_TABLE3["kinematic_calibration"][1][0]
    for series, xs in plan.items():
        scales = sorted({1.0, *xs})
        got = [results[("all", 1.0)] if x == 1.0 else results[(series, x)] for x in scales]
        metrics = {}
        for key, target, name in (("position_mean_mm", paper_pos, "position"),
                                  ("orientation_mean_deg", paper_ori, "orientation")):
            at, below, above = crossing(scales, [g[key] for g in got], target)
            metrics[f"{name}_scale_for_paper_x"] = at
            metrics[f"{name}_bracket_low_x"] = below
            metrics[f"{name}_bracket_high_x"] = above
        at = metrics["position_scale_for_paper_x"]
        metrics["identification_position_mean_at_paper_scale_mm"] = (
            float(np.interp(at, scales, [g["identification_position_mean_mm"] for g in got]))
            if np.isfinite(at) else float("nan"))
        rows += _rows("kinematic_residual", f"{series}_to_paper", metrics)
    return rows


def position_lever_mm_per_deg(robot, q, step=1e-6):
    """Mean over poses of ``|∂p/∂q_j|`` (mm of flange motion per degree of joint ``j``), ``(n,)``."""
    q = np.asarray(q, dtype=float)
    p0 = robot.fk(q)[..., :3, 3]
    lever = np.empty(q.shape[-1])
    for j in range(q.shape[-1]):
        dq = np.zeros(q.shape[-1])
        dq[j] = step
        lever[j] = np.linalg.norm((robot.fk(q + dq)[..., :3, 3] - p0) / step, axis=-1).mean() * np.pi / 180.0
    return lever


def lms_joints(cal):
    """Question 3: each joint's LMS correction in place of the ideal one, the others ideal.

    Cases ``lms_joint_j``: the ideal corrections (the optimisation's, from
    the pose measured at ``q0``) on every joint but ``j``, the LMS network's
    on ``j``; ``ideal_joint_j``: the LMS networks' on every joint but ``j``,
    the ideal one on ``j``; ``all_ideal`` and ``all_lms``.
    """
    data = cal.data
    test = data.subsets.test
    T, q0 = data.desired[test], data.q_nominal[test]
    ideal = cal.compensators["optimisation"].compensate(T, q0, data.measurements.T[test]).dq
    lms_net = cal.compensators["pisigma_lms"]
    lms = lms_net.predict(q0)
    training = np.asarray(lms_net.learning_curve_)[-1]
    lever = position_lever_mm_per_deg(data.robot.nominal, q0)

    def errors(dq):
        pos, ori = evaluate(cal.truth, T, q0 + dq)
        return {**_error_stats(pos, ori), "position_rms_mm": float(np.sqrt(np.mean(pos**2))),
                "orientation_rms_deg": float(np.sqrt(np.mean(ori**2)))}

    rows = _rows("lms_joints", "all_ideal", errors(ideal)) + _rows("lms_joints", "all_lms", errors(lms))
    for j in range(q0.shape[1]):
        only = ideal.copy()
        only[:, j] = lms[:, j]
        rows += _rows("lms_joints", f"lms_joint_{j + 1}", {
            **errors(only),
            "correction_test_rms_deg": float(np.degrees(np.sqrt(np.mean((lms[:, j] - ideal[:, j]) ** 2)))),
            "correction_training_rms_deg": float(training[j]),
            "lever_mm_per_deg": float(lever[j]),
        })
        rest = lms.copy()
        rest[:, j] = ideal[:, j]
        rows += _rows("lms_joints", f"ideal_joint_{j + 1}", errors(rest))
    return rows


def table4_poses(cal):
    """The 12 Table 4 poses (indices into the data set), chosen as :mod:`invcal.study.table4` chooses them."""
    offsets = cal.data.area.grid_offsets()
    test = cal.data.subsets.test
    return test[table4.spread_poses(offsets[test], 12)]


def table4_before_drift(cal, seed, quick=False):
    """Question 4: the 'before' mean on Table 4's poses with a drift of Table 4's length in random directions."""
    data = cal.data
    pick = table4_poses(cal)
    p_desired = data.desired[pick][:, :3, 3]
    p_before = cal.truth(data.q_nominal[pick])[:, :3, 3]  # noise-free, no drift
    e = p_before - p_desired  # (12, 3)
    length = float(np.linalg.norm(table4.DRIFT_POSITION_MM))
    rng = np.random.default_rng(np.random.SeedSequence([seed, SEED_KEYS["table4_before_drift"]]))
    u = rng.normal(size=(QUICK_DIRECTIONS if quick else DIRECTIONS, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    # a pure translation d of the measuring frame moves every measured position by d
    means = np.linalg.norm(e[None] + length * u[:, None, :], axis=-1).mean(axis=1)
    no_drift = float(np.linalg.norm(e, axis=1).mean())
    table4_robot = SimulatedRobot(data.robot.config.replace(drift_position_mm=table4.DRIFT_POSITION_MM,
                                                            drift_rotvec_rad=table4.DRIFT_ROTVEC_RAD),
                                  data.robot.nominal)
    table4_dir = float(position_error_mm(data.desired[pick], table4_robot.measured_frame(data.q_nominal[pick])).mean())
    paper_ratio = PAPER_TABLE4["before"][0] / PAPER_TABLE3["before"][0][0]
    rows = _rows("table4_before_drift", "no_drift", {
        "position_mean_mm": no_drift,
        "error_coherence_fraction": float(np.linalg.norm(e.mean(axis=0)) / no_drift),  # |mean e| / mean |e|
        "poses_count": len(pick)})
    rows += _rows("table4_before_drift", "table4_direction", {"position_mean_mm": table4_dir, "drift_mm": length})
    rows += _rows("table4_before_drift", "random_directions", {
        "directions_count": len(u), "drift_mm": length,
        "lower_fraction": float(np.mean(means < no_drift)), "higher_fraction": float(np.mean(means > no_drift)),
        "position_mean_min_mm": float(means.min()), "position_mean_median_mm": float(np.median(means)),
        "position_mean_max_mm": float(means.max()),
        # as far below the no-drift value as the paper's Table 4 'before' is below its Table 3 'before'
        "paper_ratio_x": paper_ratio,
        "at_or_below_paper_ratio_fraction": float(np.mean(means <= paper_ratio * no_drift)),
    })
    return rows


def table4_optimisation_sd(cal, seed, quick=False):
    """Question 5: the SD of the optimisation's Table 4 errors under translation, repeatability and rotation."""
    data = cal.data
    pick = table4_poses(cal)
    q = cal.compensate("optimisation", pick).q
    p_desired = data.desired[pick][:, :3, 3]
    config = data.robot.config
    rng = np.random.default_rng(np.random.SeedSequence([seed, SEED_KEYS["table4_optimisation_sd"]]))
    rows = []

    def sd(pos, axis=-1):
        return np.asarray(pos).std(axis=axis, ddof=1)

    # Table 4's drift, noise-free: a translation (and a 0.14 mrad rotation)
    drifted = SimulatedRobot(config.replace(drift_position_mm=table4.DRIFT_POSITION_MM,
                                            drift_rotvec_rad=table4.DRIFT_ROTVEC_RAD), data.robot.nominal)
    pos = np.linalg.norm(drifted.measured_frame(q)[:, :3, 3] - p_desired, axis=1)
    rows += _rows("table4_optimisation_sd", "table4_drift", {
        "position_mean_mm": float(pos.mean()), "position_sd_mm": float(sd(pos)),
        "drift_mm": float(np.linalg.norm(table4.DRIFT_POSITION_MM)),
        "drift_rotation_mrad": float(np.linalg.norm(table4.DRIFT_ROTVEC_RAD) * 1e3)})
    # no drift, the specified repeatability and the CMM's noise, many draws of one move each
    noisy = SimulatedRobot(config.replace(repeatability_sigma_rad=table4.REPEATABILITY_SIGMA_RAD), data.robot.nominal)
    draws = QUICK_DRAWS if quick else DRAWS
    measured = noisy.measure(np.broadcast_to(q, (draws,) + q.shape).copy(), rng)
    sds = sd(np.linalg.norm(measured[..., :3, 3] - p_desired, axis=-1))
    paper_sd = PAPER_TABLE4["optimisation"][1]
    rows += _rows("table4_optimisation_sd", "repeatability_only", {
        "draws_count": draws, "repeatability_sigma_rad_x1e6": table4.REPEATABILITY_SIGMA_RAD * 1e6,
        "position_sd_median_mm": float(np.median(sds)), "position_sd_max_mm": float(sds.max()),
        "position_mean_median_mm": float(np.median(np.linalg.norm(measured[..., :3, 3] - p_desired, axis=-1)
                                                   .mean(axis=-1))),
        "at_or_above_paper_fraction": float(np.mean(sds >= paper_sd))})
    # rotation drifts about the measuring frame's origin, each moving the flange 1 mm on average
    x = cal.truth(q)[:, :3, 3]  # the flange in the measuring frame's coordinates (mm), no drift
    r = np.linalg.norm(x, axis=1)
    axes = rng.normal(size=(QUICK_AXES if quick else AXES, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    lever = np.linalg.norm(np.cross(axes[:, None, :], x[None]), axis=-1).mean(axis=1)  # mm per rad
    angles = ROTATION_DISPLACEMENT_MM / lever
    R = matrix_from_rotvec(axes * angles[:, None])  # (A, 3, 3)
    moved = np.einsum("aij,pj->api", R, x)
    displacement = np.linalg.norm(moved - x[None], axis=-1).mean(axis=1)
    err = np.linalg.norm(moved - p_desired[None], axis=-1)  # (axes, poses)
    rot_sds = sd(err)
    rows += _rows("table4_optimisation_sd", "rotation_drift", {
        "axes_count": len(axes), "distance_mean_mm": float(r.mean()), "distance_min_mm": float(r.min()),
        "distance_max_mm": float(r.max()), "angle_median_deg": float(np.degrees(np.median(angles))),
        "displacement_mean_mm": float(displacement.mean()),
        "position_mean_median_mm": float(np.median(err.mean(axis=1))),
        "position_sd_median_mm": float(np.median(rot_sds)), "position_sd_min_mm": float(rot_sds.min()),
        "position_sd_max_mm": float(rot_sds.max()),
        "at_or_above_paper_fraction": float(np.mean(rot_sds >= paper_sd)),
        # the mean displacement whose median SD would be the paper's (the SD grows in proportion)
        "displacement_for_paper_sd_mm": float(ROTATION_DISPLACEMENT_MM * paper_sd / np.median(rot_sds)),
    })
    return rows


# ------------------------------------------------------------------ driver
def calibration(out, seed, quick=False):
    """The pipeline's calibration of ``seed`` with ``<out>/tuning.csv``'s hyper-parameters, the run Tables 3-4 share.

    The tuned hyper-parameters touch none of what this study uses ('before', the paper's kinematic
    calibration, the optimisation, the LMS networks); sharing the run saves computing it twice.
    """
    from .tuning import run_tuned

    return run_tuned(out, seed, quick)


def compute(out, seed, quick=False):
    """Run the five questions, write ``explain.csv`` and ``explain.json``.

    Parameters
    ----------
    out : path-like
        Output folder.
    seed : int
        The pipeline's seed (the data set, the subsets, the networks); the
        calibration is :func:`calibration`'s.
    quick : bool
        Reduced sizes (fewer scales, directions, axes and draws; the quick pipeline).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    from pathlib import Path

    out = Path(out)
    cal = calibration(out, seed, quick)
    with one_blas_thread():  # many small factorisations: threads only contend on a shared machine
        rows = (before_effects(cal) + kinematic_residual(cal, seed, quick) + lms_joints(cal)
                + table4_before_drift(cal, seed, quick) + table4_optimisation_sd(cal, seed, quick))
    config = {
        "quick": quick, "questions": list(QUESTIONS), "seed_keys": SEED_KEYS, "effects": {k: list(v) for k, v in
                                                                                            EFFECTS.items()},
        "series_scales": {k: list(v) for k, v in (QUICK_SERIES_SCALES if quick else SERIES_SCALES).items()},
        "directions": QUICK_DIRECTIONS if quick else DIRECTIONS, "axes": QUICK_AXES if quick else AXES,
        "draws": QUICK_DRAWS if quick else DRAWS, "rotation_displacement_mm": ROTATION_DISPLACEMENT_MM,
        "simulation": cal.data.robot.config.to_dict(),
    }
    return [write_rows(out / "explain.csv", rows), write_record(out, "explain", seed, config)]


# ------------------------------------------------------------------- words
class Numbers:
    """``explain.csv`` read back: ``value(question, case, metric)``, NaN where a row is missing."""

    def __init__(self, out):
        import pandas as pd

        df = pd.read_csv(Path(out) / "explain.csv")
        self._v = {(q, c, m): float(v) for q, c, m, v in zip(df.question, df.case, df.metric, df.value)}

    def value(self, question, case, metric) -> float:
        return self._v.get((question, case, metric), float("nan"))

    def has(self, question, case, metric) -> bool:
        return (question, case, metric) in self._v and np.isfinite(self._v[(question, case, metric)])

    def cases(self, question, metric) -> list:
        """The cases of ``question`` that have ``metric``, in the file's order."""
        return [c for (q, c, m) in self._v if q == question and m == metric]


def _table(out, name, **select):
    """Rows of ``<out>/<name>.csv`` matching ``select`` (column = value), as a frame indexed by ``method``."""
    import pandas as pd

    df = pd.read_csv(Path(out) / f"{name}.csv")
    for k, v in select.items():
        df = df[df[k] == v]
    return df.set_index("method")


def compare(a, b, larger="larger", smaller="smaller", rel=1e-3, same="the same as"):
    """``larger`` if ``a > b``, ``smaller`` if ``a < b``, ``same`` within a relative ``rel``."""
    if abs(a - b) <= rel * max(abs(a), abs(b), 1e-300):
        return same
    return larger if a > b else smaller


def relative(a, b, within=0.05):
    """``a`` against ``b`` in words: "within 1 % of", "12 % above", "30 % below" (``within``: the closeness band)."""
    d = a / b - 1.0
    if abs(d) < within:
        return f"within {max(int(np.ceil(abs(d) * 100)), 1)} % of"
    return f"{abs(d) * 100:.0f} % {'above' if d > 0 else 'below'}"


def _joints(js):
    js = [str(j) for j in js]
    return js[0] if len(js) == 1 else ", ".join(js[:-1]) + " and " + js[-1]


def _share_phrase(share):
    """'most of' / 'half of' / 'less than half of', from a fraction."""
    return "most of" if share > 0.5 else ("half of" if np.isclose(share, 0.5, atol=0.005) else "less than half of")


def _before_line(n, t3):
    Q = "before_effects"
    pos = t3.loc[t3.metric == "position_mm"]
    ours = {k: float(pos.loc["before", k]) for k in ("mean", "sd", "max")}
    paper = dict(zip(("mean", "sd", "max"), PAPER_TABLE3["before"][0]))
    g = {k: n.value(Q, "geometric_only", f"position_{k}_mm") for k in ("mean", "sd", "max")}
    alone = {e: n.value(Q, f"geometric+{e}", "position_sd_mm") - g["sd"] for e in EFFECTS}
    removed = {e: n.value(Q, "all", "position_sd_mm") - n.value(Q, f"all_but_{e}", "position_sd_mm") for e in EFFECTS}
    top = max(alone, key=lambda e: abs(alone[e]))
    top_removed = max(removed, key=lambda e: abs(removed[e]))
    mean_up = max(EFFECTS, key=lambda e: n.value(Q, f"geometric+{e}", "position_mean_mm"))
    mean_down = min(EFFECTS, key=lambda e: n.value(Q, f"geometric+{e}", "position_mean_mm"))
    without = n.value(Q, f"all_but_{top}", "position_sd_mm")
    closer = abs(without - paper["sd"]) < abs(ours["sd"] - paper["sd"])
    line = (
        f"- **before** ({ours['mean']:.2f} / {ours['sd']:.2f} / {ours['max']:.2f} mm mean / SD / max; paper"
        f" {paper['mean']:.2f} / {paper['sd']:.2f} / {paper['max']:.2f} mm): the simulation's magnitudes were chosen to"
        f" come close (see above). Which effect makes the spread (`explain.csv`, {Q}: the 'before' errors of our test"
        " poses on the simulated robot with each effect alone and without it): the geometric errors alone give"
        f" {g['mean']:.2f} / {g['sd']:.2f} / {g['max']:.2f} mm, an SD {relative(g['sd'], paper['sd'])} the paper's"
        f" and a max {relative(g['max'], paper['max'])} the paper's. Of the effects added to them one at a time, the"
        f" {top} error changes the SD most ({g['sd']:.2f} → {g['sd'] + alone[top]:.2f} mm; the next, the"
        f" {sorted(alone, key=lambda e: -abs(alone[e]))[1]}, by {abs(sorted(alone.values(), key=lambda v: -abs(v))[1]):.2f}"
        " mm)"
    )
    if top_removed == top:
        line += (f", and removing it from all of them changes it most too ({ours['sd']:.2f} → {without:.2f} mm,"
                 f" {relative(without, paper['sd'])} the paper's)")
        if closer:
            line += (f": the {top} error is what makes our SD {compare(ours['sd'], paper['sd'])} than the paper's"
                     f" ({ours['sd']:.2f} vs {paper['sd']:.2f} mm)")
    else:
        line += (f"; removed from all of them, the {top_removed} changes it most ({ours['sd']:.2f} →"
                 f" {n.value(Q, f'all_but_{top_removed}', 'position_sd_mm'):.2f} mm): no single effect makes our SD"
                 f" {compare(ours['sd'], paper['sd'])} than the paper's")
    up = n.value(Q, f"geometric+{mean_up}", "position_mean_mm")
    line += f". The mean: the {mean_up} error raises it most ({g['mean']:.2f} → {up:.2f} mm)"
    down = n.value(Q, f"geometric+{mean_down}", "position_mean_mm")
    if down < g["mean"]:
        line += f", the {mean_down} lowers it ({down:.2f} mm: it partly cancels the geometric errors)"
    return line + "."


def _scales_run(n, series):
    """The scales of ``series`` in ``explain.csv`` (with the default run's ×1), ascending."""
    run = {n.value("kinematic_residual", c, "scale_x") for c in n.cases("kinematic_residual", "scale_x")
           if c.startswith(f"{series}_x")}
    return sorted(run | {1.0})


def _scale_phrase(n, series, kind, label):
    Q = "kinematic_residual"
    at = n.value(Q, f"{series}_to_paper", f"{kind}_scale_for_paper_x")
    if not np.isfinite(at):
        scales = _scales_run(n, series)
        unit = " mm" if kind == "position" else "°"
        top = scales[-1]
        got = n.value(Q, "default" if top == 1.0 else f"{series}_x{top:g}",
                      "position_mean_mm" if kind == "position" else "orientation_mean_deg")
        return f"{label} ×{top:g} reaches only {got:.2f}{unit}" if np.isfinite(got) else None
    lo, hi = n.value(Q, f"{series}_to_paper", f"{kind}_bracket_low_x"), n.value(Q, f"{series}_to_paper",
                                                                                 f"{kind}_bracket_high_x")
    m = "position_mean_mm" if kind == "position" else "orientation_mean_deg"
    unit = " mm" if kind == "position" else "°"
    v_lo = n.value(Q, "default" if lo == 1.0 else f"{series}_x{lo:g}", m)
    v_hi = n.value(Q, "default" if hi == 1.0 else f"{series}_x{hi:g}", m)
    return (f"{label} ×{at:.2f} (interpolated between the runs ×{lo:g}, {v_lo:.2f}{unit}, and ×{hi:g},"
            f" {v_hi:.2f}{unit})")


def _kinematic_line(n, t3):
    Q = "kinematic_residual"
    paper_p, paper_o = PAPER_TABLE3["kinematic_calibration"][0][0], PAPER_TABLE3["kinematic_calibration"][1][0]
    ours_p = float(t3[t3.metric == "position_mm"].loc["kinematic_calibration", "mean"])
    ours_o = float(t3[t3.metric == "orientation_deg"].loc["kinematic_calibration", "mean"])
    base = n.value(Q, "default", "position_mean_mm")
    removed = {e: n.value(Q, f"{e}_x0", "position_mean_mm") for e in EFFECTS if n.has(Q, f"{e}_x0", "position_mean_mm")}
    line = (f"- **kinematic calibration** ({ours_p:.2f} mm, {ours_o:.2f}°; paper {paper_p:.2f} mm, {paper_o:.2f}°):"
            " what it leaves is the error D-H cannot represent (`explain.csv`, kinematic_residual: the paper's D-H-only"
            " identification and kinematic calibration re-run with each effect scaled, ×0 removing it). Re-run, our"
            f" simulation gives {base:.3f} mm")
    if n.has(Q, "all_x0", "position_mean_mm"):
        line += f", and {n.value(Q, 'all_x0', 'position_mean_mm'):.3f} mm with every non-geometric effect removed"
    if removed:
        top = min(removed, key=removed.get)
        drop = (base - removed[top]) / base
        line += (". Removing one effect at a time: "
                 + ", ".join(f"{e} {v:.3f} mm" for e, v in removed.items())
                 + f"; the {top} error makes {_share_phrase(drop)} the residual ({100 * drop:.0f} %)")
    scaled = [f"{e} ×{x:g} {n.value(Q, f'{e}_x{x:g}', 'position_mean_mm'):.2f} mm" for e in SERIES if e != "all"
              for x in _scales_run(n, e)[-1:] if x != 1.0]
    if scaled:
        line += ". Scaled up: " + ", ".join(scaled)
    parts = [p for p in (_scale_phrase(n, "all", "position", "every non-geometric effect"),
                         _scale_phrase(n, "registration", "position", "the registration error alone"),
                         _scale_phrase(n, "transmission", "position", "the transmission error"),
                         _scale_phrase(n, "compliance", "position", "the compliance")) if p]
    if parts:
        line += f". The paper's {paper_p:.2f} mm needs " + "; ".join(parts)
    at = n.value(Q, "all_to_paper", "position_scale_for_paper_x")
    if np.isfinite(at):
        line += (f": the paper's robot left {compare(at, 1.0, 'more', 'less')} unmodelled error than our simulation"
                 f" ({at:.2f} times ours, scaled alike)")
        ident_at = n.value(Q, "all_to_paper", "identification_position_mean_at_paper_scale_mm")
        ratio_paper = paper_p / PAPER_IDENTIFICATION_AFTER_MM
        cases = n.cases(Q, "scale_x")
        ratios = [n.value(Q, c, "position_mean_mm") / n.value(Q, c, "identification_position_mean_mm") for c in cases
                  if n.value(Q, c, "identification_position_mean_mm") > 0.05]
        ratio_ours = n.value(Q, "default", "position_mean_mm") / n.value(Q, "default", "identification_position_mean_mm")
        matches = abs(ident_at / PAPER_IDENTIFICATION_AFTER_MM - 1.0) <= 0.1
        line += (f". At that scale the identification residual is {ident_at:.2f} mm,"
                 f" {relative(ident_at, PAPER_IDENTIFICATION_AFTER_MM, 0.1)} the paper's"
                 f" {PAPER_IDENTIFICATION_AFTER_MM:.2f} mm (the paper's test residual is {ratio_paper:.2f} times its"
                 f" identification residual, ours {ratio_ours:.2f} times)")
        if matches:
            line += ": scaled alike, our errors give both of the paper's residuals"
        elif ratios and max(ratios) < ratio_paper:
            line += (f", and no run gives the paper's ratio (at most {max(ratios):.2f}): scaling our errors matches"
                     " the paper's test residual or its identification residual, not both")
        elif ratios and min(ratios) > ratio_paper:
            line += (f", and no run gives the paper's ratio (at least {min(ratios):.2f}): scaling our errors matches"
                     " the paper's test residual or its identification residual, not both")
    o_parts = [p for p in (_scale_phrase(n, "all", "orientation", "every non-geometric effect"),
                           _scale_phrase(n, "cube", "orientation", "the cube's misalignment alone")) if p]
    if o_parts:
        line += f". In orientation the paper's {paper_o:.2f}° needs " + "; ".join(o_parts)
        o_at = n.value(Q, "all_to_paper", "orientation_scale_for_paper_x")
        if np.isfinite(o_at):
            line += (f": in orientation the paper's robot left {compare(o_at, 1.0, 'more', 'less')} unmodelled error"
                     f" than our simulation ({o_at:.2f} times ours)")
    return line + "."


def _lms_line(n, t3):
    Q = "lms_joints"
    paper_p, paper_o = PAPER_TABLE3["pisigma_lms"][0][0], PAPER_TABLE3["pisigma_lms"][1][0]
    pos, ori = t3[t3.metric == "position_mm"], t3[t3.metric == "orientation_deg"]
    ours_p, ours_o = float(pos.loc["pisigma_lms", "mean"]), float(ori.loc["pisigma_lms", "mean"])
    joints = [j for j in range(1, 7) if n.has(Q, f"lms_joint_{j}", "position_mean_mm")]

    def shares(kind):
        floor = n.value(Q, "all_ideal", f"{kind}_rms_{'mm' if kind == 'position' else 'deg'}") ** 2
        c = {j: max(n.value(Q, f"lms_joint_{j}", f"{kind}_rms_{'mm' if kind == 'position' else 'deg'}") ** 2 - floor,
                    0.0) for j in joints}
        total = sum(c.values())
        return {j: v / total for j, v in c.items()} if total > 0 else {j: 0.0 for j in joints}

    def leaders(share):
        order, acc, chosen = sorted(share, key=lambda j: -share[j]), 0.0, []
        for j in order:
            chosen.append(j)
            acc += share[j]
            if acc > 0.5:
                break
        return chosen, acc

    sp, so = shares("position"), shares("orientation")
    lead_p, acc_p = leaders(sp)
    lead_o, acc_o = leaders(so)
    j1 = lead_p[0]
    wrist_levers = ", ".join(f"{n.value(Q, f'lms_joint_{j}', 'lever_mm_per_deg'):.1f}" for j in joints if j > 3)
    line = (
        f"- **pi-sigma, the paper's LMS** ({ours_p:.2f} mm, {ours_o:.2f}°; paper {paper_p:.2f} mm, {paper_o:.2f}°):"
        f" {compare(ours_p, paper_p, 'worse', 'better')} in position, {compare(ours_o, paper_o, 'worse', 'better')} in"
        " orientation. Joint by joint (`explain.csv`, lms_joints: the test poses with the ideal corrections, the"
        " optimisation's, on every joint but one, whose correction is its LMS network's; the ideal corrections alone"
        f" leave {n.value(Q, 'all_ideal', 'position_mean_mm'):.3f} mm): the networks of joints {_joints(joints)},"
        " each alone, leave "
        + ", ".join(f"{n.value(Q, f'lms_joint_{j}', 'position_mean_mm'):.2f}" for j in joints)
        + f" mm. Of the sum of these single-joint squared errors joint{'s' if len(lead_p) > 1 else ''}"
        f" {_joints(lead_p)} make{'' if len(lead_p) > 1 else 's'} {_share_phrase(acc_p)} it ({100 * acc_p:.0f} %). Joint {j1}'s network is off by"
        f" {n.value(Q, f'lms_joint_{j1}', 'correction_test_rms_deg'):.3f}° RMS on the test poses"
        f" ({n.value(Q, f'lms_joint_{j1}', 'correction_training_rms_deg'):.3f}° in training, Fig. 4;"
        f" {'above' if n.value(Q, f'lms_joint_{j1}', 'correction_training_rms_deg') > 0.1 else 'below'} the paper's 0.1°),"
        f" and a degree of joint {j1} moves the flange {n.value(Q, f'lms_joint_{j1}', 'lever_mm_per_deg'):.1f} mm"
        f" (joints {_joints([j for j in joints if j > 3])}: {wrist_levers} mm per degree)."
        f" With joint {j1}'s correction ideal and the other five networks' the error is"
        f" {n.value(Q, f'ideal_joint_{j1}', 'position_mean_mm'):.2f} mm,"
        f" {compare(n.value(Q, f'ideal_joint_{j1}', 'position_mean_mm'), paper_p, 'above', 'below', rel=0.05, same='at')}"
        f" the paper's {paper_p:.2f} mm. In orientation, of the same sum, joint{'s' if len(lead_o) > 1 else ''}"
        f" {_joints(lead_o)} make{'' if len(lead_o) > 1 else 's'} {_share_phrase(acc_o)} it ({100 * acc_o:.0f} %)"
    )
    # why the paper's networks ended worse in orientation than ours is not run here, so not stated
    return line + "."


def _table4_before_line(n, out):
    Q = "table4_before_drift"
    paper4, paper3 = PAPER_TABLE4["before"][0], PAPER_TABLE3["before"][0][0]
    try:
        ours = float(_table(out, "table4", scenario="later").loc["before", "mean"])
    except (FileNotFoundError, KeyError):
        ours = n.value(Q, "table4_direction", "position_mean_mm")
    no_drift = n.value(Q, "no_drift", "position_mean_mm")
    ours3 = float(_table(out, "table3", metric="position_mm").loc["before", "mean"])
    low = n.value(Q, "random_directions", "lower_fraction")
    high = n.value(Q, "random_directions", "higher_fraction")
    enough = n.value(Q, "random_directions", "at_or_below_paper_ratio_fraction")
    table_dir = n.value(Q, "table4_direction", "position_mean_mm")
    line = (
        f"- **Table 4, before** (ours {ours:.2f} mm; paper {paper4:.2f} mm): the paper's Table 4 'before' is"
        f" {compare(paper4, paper3, 'above', 'below')} its Table 3 'before' ({paper3:.2f} mm), ours is"
        f" {compare(ours, ours3, 'above', 'below')} our Table 3 'before' ({ours3:.2f} mm). On the 12 poses with no drift ours is"
        f" {no_drift:.2f} mm; Table 4's {n.value(Q, 'table4_direction', 'drift_mm'):.1f} mm drift"
        f" {compare(table_dir, no_drift, 'raises', 'lowers', same='keeps')} it to {table_dir:.2f} mm. The same"
        f" drift in {int(n.value(Q, 'random_directions', 'directions_count'))} random directions (`explain.csv`, {Q})"
        f" lowers the mean in {100 * low:.0f} % of them and raises it in {100 * high:.0f} %, from"
        f" {n.value(Q, 'random_directions', 'position_mean_min_mm'):.2f} to"
        f" {n.value(Q, 'random_directions', 'position_mean_max_mm'):.2f} mm; {100 * enough:.0f} % lower it by at least"
        f" the paper's factor (×{n.value(Q, 'random_directions', 'paper_ratio_x'):.3f}, its Table 4 over its Table 3). The 'before' errors"
        " of the 12 poses point nearly one way (the length of their mean is"
        f" {100 * n.value(Q, 'no_drift', 'error_coherence_fraction'):.0f} % of their mean length), so a drift adds or"
        f" subtracts with its direction: a {n.value(Q, 'random_directions', 'drift_mm'):.1f} mm drift is"
        f" {'consistent' if enough >= 0.05 else 'hardly consistent'} with the paper's lower 'before'"
        f" ({100 * enough:.0f} % of directions), and the direction chosen for Table 4"
        f" (`DRIFT_POSITION_MM`) points {'with' if table_dir > no_drift else 'against'} the errors."
    )
    return line


def _table4_sd_line(n, out):
    Q = "table4_optimisation_sd"
    paper_mean, paper_sd = PAPER_TABLE4["optimisation"][0], PAPER_TABLE4["optimisation"][1]
    try:
        ours = float(_table(out, "table4", scenario="later").loc["optimisation", "sd"])
    except (FileNotFoundError, KeyError):
        ours = n.value(Q, "table4_drift", "position_sd_mm")
    cases = {  # (SD, mean) of the optimisation's errors on the 12 poses (mm)
        "Table 4's translation drift": (n.value(Q, "table4_drift", "position_sd_mm"),
                                        n.value(Q, "table4_drift", "position_mean_mm")),
        "the specified repeatability alone": (n.value(Q, "repeatability_only", "position_sd_median_mm"),
                                              n.value(Q, "repeatability_only", "position_mean_median_mm")),
        "a rotation drift": (n.value(Q, "rotation_drift", "position_sd_median_mm"),
                             n.value(Q, "rotation_drift", "position_mean_median_mm")),
    }
    best = min(cases, key=lambda k: abs(np.log(cases[k][0] / paper_sd)))
    translation = "Table 4's translation drift"
    v = {m: n.value(Q, "rotation_drift", m) for m in (
        "distance_min_mm", "distance_max_mm", "angle_median_deg", "displacement_mean_mm", "axes_count",
        "position_sd_min_mm", "position_sd_max_mm", "at_or_above_paper_fraction", "displacement_for_paper_sd_mm")}
    return (
        f"- **Table 4, the optimisation's SD** (ours {ours:.3f} mm; paper {paper_sd:.3f} mm): our drift is a"
        f" {n.value(Q, 'table4_drift', 'drift_mm'):.1f} mm translation (with a"
        f" {n.value(Q, 'table4_drift', 'drift_rotation_mrad'):.2f} mrad rotation), the same at every pose, so it moves"
        " every error alike: noise-free"
        f" it leaves an SD of {cases[translation][0]:.3f} mm"
        f" (`explain.csv`, {Q}). The Puma's specified repeatability alone"
        f" ({n.value(Q, 'repeatability_only', 'repeatability_sigma_rad_x1e6'):g} µrad per joint, no drift) gives"
        f" {cases['the specified repeatability alone'][0]:.4f} mm (median of"
        f" {int(n.value(Q, 'repeatability_only', 'draws_count'))} draws, at most"
        f" {n.value(Q, 'repeatability_only', 'position_sd_max_mm'):.4f};"
        f" {100 * n.value(Q, 'repeatability_only', 'at_or_above_paper_fraction'):.0f} % reach the paper's). A rotation"
        " of the measuring frame moves each pose in proportion to its distance from the frame's origin"
        f" ({v['distance_min_mm']:.0f}-{v['distance_max_mm']:.0f} mm here): rotations of a median"
        f" {v['angle_median_deg']:.3f}° that move the flange {v['displacement_mean_mm']:.2f} mm on average give an SD"
        f" of {cases['a rotation drift'][0]:.3f} mm (median over {int(v['axes_count'])} axes,"
        f" {v['position_sd_min_mm']:.3f}-{v['position_sd_max_mm']:.3f} mm;"
        f" {100 * v['at_or_above_paper_fraction']:.0f} % of the axes reach the paper's); the paper's SD needs"
        f" {v['displacement_for_paper_sd_mm']:.2f} mm of mean displacement. Of the three, {best} gives the spread"
        f" nearest the paper's ({cases[best][0]:.3f} mm, with a mean error of {cases[best][1]:.2f} mm; the paper's"
        f" optimisation {paper_mean:.2f} mm)."
    )


def explanation_lines(out) -> list:
    """REPORT.md's "Differences and causes" bullets for questions 1-5, computed from the study outputs.

    Parameters
    ----------
    out : path-like
        The folder holding ``explain.csv``, ``table3.csv`` and (for the Table 4
        figures quoted) ``table4.csv``.

    Returns
    -------
    list of str
        One markdown bullet per question, in the order of ``QUESTIONS``.
        Every comparative word is chosen from the numbers.
    """
    n = Numbers(out)
    t3 = _table(out, "table3")
    return [_before_line(n, t3), _kinematic_line(n, t3), _lms_line(n, t3), _table4_before_line(n, out),
            _table4_sd_line(n, out)]


def check_lines(out) -> str:
    """REPORT.md's "Checks" line, from ``<out>/table3.csv``.

    'before' within 15 % of the paper's; optimisation 0.01 mm or better; the
    paper's network (``pisigma_lms``, the paper's LMS training) against the
    paper's 0.647 mm. Methods are compared with each other over the report
    seeds (:mod:`invcal.study.report_seeds`), not on this one robot.
    """
    t3 = _table(out, "table3", metric="position_mm")

    def pos(method):
        return float(t3.loc[method, "mean"])

    def yes(ok):
        return "yes" if ok else "NO"

    before, paper_before = pos("before"), PAPER_TABLE3["before"][0][0]
    lms, paper_nn = pos("pisigma_lms"), PAPER_TABLE3["pisigma_lms"][0][0]
    parts = [
        (f"'before' within 15 % of the paper's {paper_before:.2f} mm: {yes(abs(before / paper_before - 1) <= 0.15)}"
         f" ({before / paper_before - 1:+.0%})"),
        f"optimisation 0.01 mm or better: {yes(pos('optimisation') <= 0.01)} ({pos('optimisation'):.4f} mm)",
        (f"the paper's network (`pisigma_lms`) within 15 % of the paper's {paper_nn:.3f} mm:"
         f" {yes(abs(lms / paper_nn - 1) <= 0.15)} ({lms:.3f} mm, {lms / paper_nn - 1:+.0%},"
         f" {compare(lms, paper_nn, 'worse', 'better')})"),
    ]
    # comparisons between methods are made over the report seeds (Table 3 over several robots), not here
    return "Checks against the paper (this robot): " + "; ".join(parts) + "."
