"""Beyond the paper: does a calibration generalise? A mobile manipulator measured by motion capture.

The robot is the simulated analogue in ``invcal/model/data/mobile_manipulator.urdf``
(a torso lift and a 7-joint arm; the chain from ``base_footprint`` to
``arm_7_link``, 8 joints), its true geometry, motion-capture frame, hand
markers, backlash and noise simulated by
:class:`invcal.measure.chain_simulation.SimulatedChain` (defaults of
:class:`~invcal.measure.chain_simulation.ChainSimulationConfig`: errors of
0.75 mm and 0.2° SD on every placement and offset, 4 markers on an 80 mm
plate, 0.3 mm noise, 0.05-0.1° of backlash on the shoulder and the elbow).

Protocol, per replicate seed (each its own robot, set-up and postures):

* **training**: ``n_training`` (37) postures, each joint uniform within its
  *training range*, the central ``training_fraction`` (60 %) of its limits;
  all markers measured at each;
* held-out, each all markers, new noise and backlash draws:

  - ``repeated``: the training postures measured again (in a new order);
  - ``new``: ``n_heldout`` new postures within the training ranges;
  - ``out_of_range``: ``n_heldout`` postures with *every* joint outside its
    training range, within its limits.

Fit variants (``identify`` with ``frames=True``, Gauss-Newton Hessian; the
markers' points are always identified, starting from the registration, the
model is not told them):

* ``registration``: the base and the markers only (the nominal geometry);
* ``offsets``: plus the joint offsets;
* ``full``: every kinematic error the convention keeps;
* ``full_prior``: ``full`` with a Gaussian prior on the kinematic errors
  (``S_mm`` on lengths, ``S_deg`` on angles, none on base and markers),
  ``(S_mm, S_deg)`` chosen among ``priors`` on **validation** replicates
  (seeds ``seed + 1000 + k``, their own robots and postures), never on the
  reported ones: the one with the lowest mean held-out RMS there over
  ``new`` and ``out_of_range`` postures (:func:`validation_scores`);
* ``full_prior_estimated``: ``full_prior``'s SDs as the prior's *shape*,
  its scale estimated from the training data with the noise (the evidence
  fixed point of ``identify(..., estimate_prior=True)``): what ``invcal
  identify`` does by default;
* ``full_1marker``: ``full`` from the first marker ``m1`` only (4 times fewer
  rows; compare with ``full`` on ``m1``);
* ``truth``: not a fit, the simulated true robot (noise and backlash are
  all that is left: the floor).

Writes ``generalisation.csv`` (long form: ``seed, variant, group, marker,
position_rms_mm, model_error_rms_mm, n_points, free_parameters, iterations,
status``; ``marker`` a marker's name or ``all``; ``position_rms_mm`` the RMS
3-D distance between measured and predicted marker positions,
``model_error_rms_mm`` between predicted and the true noise- and
backlash-free positions), ``generalisation_validation.csv`` (the prior
choice), ``generalisation_differences.csv`` (paired differences between
variants over the replicate seeds, 95 % t-intervals),
``generalisation_poses.csv`` (every posture of every group),
``generalisation.md`` (the summary, every sentence computed from the
numbers), ``generalisation.json`` (config, seeds, diagnostics; also the
wall time of every fit, the only non-deterministic content) and
``generalisation.png``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass, field
from importlib import resources

import numpy as np
import pandas as pd
from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

from ..fileio import atomic_write_text
from ..identify.identification import IdentificationInputError, identify, residuals_of
from ..measure.chain_simulation import ChainSimulationConfig, SimulatedChain
from ..measure.measurements import Measurements, joint_column_names
from ..model.urdf_import import chain_from_urdf
from .common import write_record, write_rows
from .plotting import figure, save
from .stats import t_interval

URDF = "mobile_manipulator.urdf"
TIP_LINK = "arm_7_link"
#: Fits in order of how much they free (the order of preference between equals).
FITS = ("registration", "offsets", "full", "full_prior", "full_prior_estimated")
#: The fits that free the same (every) kinematic error and differ only in the prior.
FULL_FAMILY = ("full", "full_prior", "full_prior_estimated")
VARIANTS = FITS + ("full_1marker", "truth")
GROUPS = ("training", "repeated", "new", "out_of_range")
HELD_OUT = GROUPS[1:]
#: Sub-streams of a replicate's seed.
STREAM_ROBOT, STREAM_POSTURES, STREAM_VISITS = 0, 1, 2
#: Validation replicates are seeds ``seed + VALIDATION_OFFSET + k``; the reported ones ``seed + k``.
VALIDATION_OFFSET = 1000
#: The robustness replicates (true errors larger than the prior: ``misspecified_errors``) are ``seed + 2000 + k``.
MISSPECIFIED_OFFSET = 2000
#: A fit that frees more is recommended over a simpler one only if the simpler one may be worse by more than
#: this fraction of the better one's mean held-out RMS: the simpler one is kept when the upper 95 % bound of
#: (simpler - better), paired over the seeds, stays below it on both ``new`` and ``out_of_range`` postures.
EQUIVALENCE_FRACTION = 0.02
HESSIAN = "gauss-newton"


@dataclass(frozen=True)
class GeneralisationConfig:
    """Sizes of the study (``quick``: the reduced one for tests)."""

    n_seeds: int = 5
    n_validation_seeds: int = 3
    n_training: int = 37
    n_heldout: int = 37
    training_fraction: float = 0.6
    #: Candidate priors ``(S_mm, S_deg)`` for ``full_prior``.
    priors: tuple = ((0.5, 0.1), (1.0, 0.2), (2.0, 0.5))
    simulation: ChainSimulationConfig = field(default_factory=ChainSimulationConfig)
    #: The robustness check: the true errors' SDs ``(mm, deg)`` of a robot built worse than the prior assumes
    #: (a user's URDF may be off by more than the simulated robots), and how many replicates of it.
    misspecified_errors: tuple = (3.0, 1.0)
    n_misspecified_seeds: int = 5

    @classmethod
    def quick(cls) -> GeneralisationConfig:
        return cls(n_seeds=2, n_validation_seeds=1, n_heldout=12, priors=((0.5, 0.1), (2.0, 0.5)),
                   n_misspecified_seeds=1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["priors"] = [list(p) for p in self.priors]
        d["misspecified_errors"] = list(self.misspecified_errors)
        d["simulation"] = self.simulation.to_dict()
        return d


def nominal_chain():
    """The nominal chain of the packaged URDF, ``base_footprint`` to ``arm_7_link``."""
    with resources.as_file(resources.files("invcal.model").joinpath("data", URDF)) as path:
        return chain_from_urdf(path, tip_link=TIP_LINK)


def _rng(seed, stream):
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream)]))


def training_ranges(chain, fraction):
    """``(lower, upper)`` (n,) of the training ranges: the central ``fraction`` of each joint's limits."""
    mid, half = 0.5 * (chain.lower + chain.upper), 0.5 * fraction * (chain.upper - chain.lower)
    return mid - half, mid + half


def _outside(chain, lo, hi, count, rng):
    """``count`` postures with every joint uniform over its limits minus its training range ``[lo, hi]``."""
    below, above = lo - chain.lower, chain.upper - hi
    u = rng.uniform(0.0, 1.0, (count, chain.n)) * (below + above)
    return np.where(u < below, chain.lower + u, hi + (u - below))


@dataclass
class Replicate:
    """One simulated robot and its measurements: ``postures[group]`` (N, n), ``measured[group]`` (long form)."""

    seed: int
    robot: SimulatedChain
    postures: dict
    measured: dict


def simulate_replicate(seed, config: GeneralisationConfig, nominal=None) -> Replicate:
    """The robot, the postures of every group and their measurements, for one replicate seed."""
    nominal = nominal_chain() if nominal is None else nominal
    robot = SimulatedChain(nominal, _rng(seed, STREAM_ROBOT), config.simulation)
    rng = _rng(seed, STREAM_POSTURES)
    lo, hi = training_ranges(nominal, config.training_fraction)
    train = rng.uniform(lo, hi, (config.n_training, nominal.n))
    postures = {
        "training": train,
        "repeated": train[rng.permutation(config.n_training)],
        "new": rng.uniform(lo, hi, (config.n_heldout, nominal.n)),
        "out_of_range": _outside(nominal, lo, hi, config.n_heldout, rng),
    }
    visits = _rng(seed, STREAM_VISITS)
    prefixes = {"training": "t", "repeated": "r", "new": "n", "out_of_range": "o"}
    measured = {g: robot.measure(postures[g], visits, prefix=prefixes[g], source=f"simulation {g}") for g in GROUPS}
    return Replicate(int(seed), robot, postures, measured)


def _only(meas: Measurements, marker) -> Measurements:
    return meas.subset(np.array([m == marker for m in meas.marker]))


def _names(nominal, markers):
    return nominal.with_markers({m: np.zeros(3) for m in markers}).error_names(True)


def free_choice(nominal, markers, variant):
    """``choose`` (bool over the error names) of a fit variant, or ``None`` for everything."""
    names = _names(nominal, markers)
    frame = np.array([n.startswith(("dbase_", "dmarker_")) for n in names])
    if variant == "registration":
        return frame
    if variant == "offsets":
        return frame | np.array([n.endswith((".dtheta_rad", ".doffset_mm")) for n in names])
    return None


def prior_sd(nominal, markers, s_mm, s_deg):
    """``S_mm`` on kinematic lengths, ``S_deg`` (as rad) on kinematic angles, ``inf`` on the base and markers."""
    names = _names(nominal, markers)
    frame = np.array([n.startswith(("dbase_", "dmarker_")) for n in names])
    sd = np.array([s_mm if n.endswith("_mm") else np.radians(s_deg) for n in names])
    return np.where(frame, np.inf, sd)


def fit(nominal, meas, variant, prior=None):
    """Identify one variant from ``meas``; ``(result or None, status, seconds, message)``."""
    markers = meas.marker_names
    kwargs = {"choose": free_choice(nominal, markers, variant)}
    if variant in ("full_prior", "full_prior_estimated"):
        kwargs["prior_sd"] = prior_sd(nominal, markers, *prior)
        kwargs["estimate_prior"] = variant == "full_prior_estimated"
    t0 = time.perf_counter()
    try:
        res = identify(nominal, meas, frames=True, hessian=HESSIAN, **kwargs)
    except IdentificationInputError as exc:
        return None, "refused", time.perf_counter() - t0, str(exc)
    return res, res.status, time.perf_counter() - t0, res.message


def _rms(d):
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) if len(d) else float("nan")


def evaluate_rows(seed, variant, robot_model, sim, measured, markers, free, iterations, status):
    """CSV rows of one model on every group: per marker and ``all``."""
    rows = []
    for group in GROUPS:
        meas = measured[group]
        if markers != sim.marker_names:
            meas = meas.subset(np.array([m in markers for m in meas.marker]))
        if robot_model is None:
            err = model = np.full((len(meas), 3), np.nan)
        else:
            err = residuals_of(robot_model, meas)[:, :3]
            index = meas.marker_index(sim.marker_names)
            model = robot_model.marker_positions(meas.q, meas.marker_index(robot_model.marker_names)) \
                - sim.marker_positions(meas.q, index)
        labels = np.array(meas.marker)
        for marker in (*markers, "all") if len(markers) > 1 else markers:
            pick = np.ones(len(meas), bool) if marker == "all" else labels == marker
            rows.append({"seed": seed, "variant": variant, "group": group, "marker": marker,
                         "position_rms_mm": _rms(err[pick]), "model_error_rms_mm": _rms(model[pick]),
                         "n_points": int(pick.sum()), "free_parameters": free, "iterations": iterations,
                         "status": status})
    return rows


def _diagnostics(res):
    if res is None:
        return {}
    post = res.extra.get("posterior", {})
    out = {"success": bool(res.success), "condition_number": float(res.extra.get("condition_number", float("nan"))),
           "warnings": len(res.extra.get("warnings", [])), "posterior_noise_mm": float(post.get("noise_mm", np.nan))}
    if "noise_mm" in res.extra:
        out["prior_noise_mm"] = float(res.extra["noise_mm"])
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def run_replicate(rep: Replicate, nominal, prior, variants=VARIANTS):
    """Every variant on one replicate: ``(csv rows, diagnostics, seconds per fit)``."""
    rows, diag, seconds = [], {}, {}
    sim, train = rep.robot, rep.measured["training"]
    for variant in variants:
        if variant == "truth":
            rows += evaluate_rows(rep.seed, variant, sim.true, sim, rep.measured, sim.marker_names, 0, 0,
                                  "simulated truth")
            continue
        markers = sim.marker_names[:1] if variant == "full_1marker" else sim.marker_names
        data = _only(train, markers[0]) if len(markers) == 1 else train
        res, status, secs, message = fit(nominal, data, variant.replace("_1marker", ""), prior)
        seconds[variant] = secs
        diag[variant] = {**_diagnostics(res), **({"message": message} if message else {})}
        rows += evaluate_rows(rep.seed, variant, None if res is None else res.robot, sim, rep.measured, markers,
                              0 if res is None else int(res.free.sum()), 0 if res is None else res.iterations,
                              status)
    return rows, diag, seconds


def choose_prior(config, seed, nominal):
    """Validation: every candidate prior on the validation replicates; ``(chosen (S_mm, S_deg), rows, seconds)``."""
    rows, seconds = [], []
    for k in range(config.n_validation_seeds):
        rep = simulate_replicate(seed + VALIDATION_OFFSET + k, config, nominal)
        for s_mm, s_deg in config.priors:
            res, status, secs, _ = fit(nominal, rep.measured["training"], "full_prior", (s_mm, s_deg))
            seconds.append(secs)
            for group in ("new", "out_of_range"):
                e = (residuals_of(res.robot, rep.measured[group])[:, :3] if res is not None
                     else np.full((len(rep.measured[group]), 3), np.nan))
                rows.append({"seed": rep.seed, "prior_mm": s_mm, "prior_deg": s_deg, "group": group,
                             "position_rms_mm": _rms(e), "n_points": len(e), "status": status})
    best = validation_scores(pd.DataFrame(rows)).idxmin()
    return (float(best[0]), float(best[1])), rows, seconds


def validation_scores(val):
    """Per candidate prior ``(S_mm, S_deg)``: the mean over validation seeds and the groups ``new`` and
    ``out_of_range`` of the held-out RMS (mm), the criterion that chooses the prior."""
    part = val[val.group.isin(("new", "out_of_range"))]
    return part.groupby(["prior_mm", "prior_deg"], sort=False)["position_rms_mm"].mean()


#: Paired comparisons ``(variant, baseline, marker)``: every pair of fits on all markers, and 1 vs 4 markers on m1.
PAIRS = tuple((a, b, "all") for i, b in enumerate(FITS) for a in FITS[i + 1:]) + (("full_1marker", "full", "m1"),)


def differences(df):
    """Rows of the paired differences ``variant - baseline`` of held-out RMS over the seeds, per group."""
    rows = []
    for variant, baseline, marker in PAIRS:
        for group in HELD_OUT:
            def series(v, group=group, marker=marker):
                part = df[(df.variant == v) & (df.group == group) & (df.marker == marker)]
                return part.set_index("seed")["position_rms_mm"]

            d = (series(variant) - series(baseline)).dropna()
            mean, lo, hi = t_interval(d.to_numpy()) if len(d) else (float("nan"),) * 3
            rows.append({"variant": variant, "baseline": baseline, "group": group, "marker": marker,
                         "n_seeds": len(d), "mean_difference_mm": mean, "ci95_low_mm": lo, "ci95_high_mm": hi,
                         "seeds_better": int((d < 0).sum())})
    return rows


def _per_seed(df, variant, group, marker="all"):
    part = df[(df.variant == variant) & (df.group == group) & (df.marker == marker)]
    return part.set_index("seed")["position_rms_mm"]


def generalisation_score(df, variant):
    """Per seed: the mean of the held-out RMS on ``new`` and on ``out_of_range`` postures (all markers), mm."""
    return (_per_seed(df, variant, "new") + _per_seed(df, variant, "out_of_range")) / 2.0


def run_misspecified(config, seed, nominal, prior):
    """The robustness replicates: :data:`FULL_FAMILY` on robots whose errors exceed the prior; CSV rows."""
    errors_mm, errors_deg = config.misspecified_errors
    worse = dataclasses.replace(config, simulation=config.simulation.replace(length_sd_mm=errors_mm,
                                                                             angle_sd_deg=errors_deg))
    rows = []
    for k in range(config.n_misspecified_seeds):
        rep = simulate_replicate(seed + MISSPECIFIED_OFFSET + k, worse, nominal)
        for variant in FULL_FAMILY:
            res, status, _, _ = fit(nominal, rep.measured["training"], variant, prior)
            for group in ("new", "out_of_range"):
                e = (residuals_of(res.robot, rep.measured[group])[:, :3] if res is not None
                     else np.full((len(rep.measured[group]), 3), np.nan))
                rows.append({"seed": rep.seed, "variant": variant, "group": group, "errors_mm": errors_mm,
                             "errors_deg": errors_deg, "position_rms_mm": _rms(e), "status": status})
    return rows


def recommend(df, mis):
    """The default fit; ``(variant, reason)``.

    1. The free set: of :data:`FITS`, the best by :func:`generalisation_score`
       is compared with each fit that frees fewer parameters
       (``registration``, ``offsets``); the one that frees least of those worse
       by at most :data:`EQUIVALENCE_FRACTION` of the best's score (upper 95 %
       bound of the paired difference over the seeds) on both ``new`` and
       ``out_of_range`` postures is chosen, else the full set.
    2. The prior, among :data:`FULL_FAMILY` (the same free set): the one of
       least worst-case regret over the two scenarios, the reported robots
       and the robustness ones (errors beyond the prior, ``mis``), the regret
       being its mean score minus the family's best mean score in that
       scenario. A default must serve the robot the user has, which the
       study cannot see.
    """
    score = {v: generalisation_score(df, v) for v in FITS}
    mean = {v: float(score[v].mean()) if score[v].notna().all() else np.inf for v in FITS}
    best = min(FITS, key=lambda v: mean[v])
    margin = EQUIVALENCE_FRACTION * mean[best]
    for simpler in ("registration", "offsets"):
        if simpler == best:
            break
        bounds = [t_interval((_per_seed(df, simpler, g) - _per_seed(df, best, g)).to_numpy())[2]
                  for g in ("new", "out_of_range")]
        if all(np.isfinite(b) and b <= margin for b in bounds):
            return simpler, (f"`{best}` has the lowest mean score ({mean[best]:.3f} mm), but `{simpler}` frees less "
                             f"and is worse by at most {margin:.3f} mm ({100 * EQUIVALENCE_FRACTION:g} % of it; "
                             f"upper 95 % bounds of the paired difference {bounds[0]:+.3f} mm on `new`, "
                             f"{bounds[1]:+.3f} mm out of range)")
    mis_score = {v: float(mis[mis.variant == v].groupby("seed").position_rms_mm.mean().mean()) for v in FULL_FAMILY}
    regret = {}
    for v in FULL_FAMILY:
        regret[v] = max(mean[v] - min(mean[u] for u in FULL_FAMILY),
                        mis_score[v] - min(mis_score[u] for u in FULL_FAMILY))
    choice = min(FULL_FAMILY, key=lambda v: (regret[v], FULL_FAMILY.index(v)))
    simpler_text = "; ".join(
        f"`{v}` minus `{choice}` " + _fmt_ci(*t_interval((generalisation_score(df, v) - generalisation_score(df, choice))
                                                         .to_numpy()), signed=True) + " mm" for v in ("offsets",))
    table = ", ".join(f"`{v}` {mean[v]:.3f} / {mis_score[v]:.3f} mm (regret {regret[v]:.3f})" for v in FULL_FAMILY)
    return choice, (f"freeing every error beats freeing less ({simpler_text} on the score, paired over the seeds), "
                    f"and among the fits of that free set (mean score on the reported robots / on the robots built "
                    f"worse than the prior: {table}) it has the least worst-case regret")


def compute(out, seed, quick=False):
    config = GeneralisationConfig.quick() if quick else GeneralisationConfig()
    t_start = time.perf_counter()
    nominal = nominal_chain()
    prior, validation, val_seconds = choose_prior(config, seed, nominal)
    rows, diagnostics, timing, poses = [], {}, [], []
    seeds = [seed + k for k in range(config.n_seeds)]
    for s in seeds:
        rep = simulate_replicate(s, config, nominal)
        r, diag, secs = run_replicate(rep, nominal, prior)
        rows += r
        diagnostics[str(s)] = {"fits": diag, "backlash_deg": {j: float(np.degrees(b)) for j, b in
                                                            zip(nominal.joint_names, rep.robot.backlash_rad) if b > 0},
                               "instrument_distance_mm": float(np.linalg.norm(rep.robot.base[:3, 3]))}
        timing += [{"seed": s, "variant": v, "seconds": t} for v, t in secs.items()]
        columns, K = joint_column_names(nominal.joint_units), len(rep.robot.marker_names)
        for group in GROUPS:
            for k, q in enumerate(rep.postures[group]):
                poses.append({"seed": s, "group": group, "pose_id": rep.measured[group].pose_id[k * K],
                              **dict(zip(columns, map(float, q)))})
    diff = differences(pd.DataFrame(rows))
    lo, hi = training_ranges(nominal, config.training_fraction)
    misspecified = run_misspecified(config, seed, nominal, prior)
    files = [write_rows(out / "generalisation.csv", rows),
             write_rows(out / "generalisation_misspecified.csv", misspecified),
             write_rows(out / "generalisation_validation.csv", validation),
             write_rows(out / "generalisation_differences.csv", diff),
             write_rows(out / "generalisation_poses.csv", poses)]
    choice, _ = recommend(pd.DataFrame(rows), pd.DataFrame(misspecified))
    files.append(summarise(out, prior, config))
    files.append(write_record(out, "generalisation", seed, {
        "quick": quick, "study": config.to_dict(), "seeds": seeds,
        "validation_seeds": [seed + VALIDATION_OFFSET + k for k in range(config.n_validation_seeds)],
        "misspecified_seeds": [seed + MISSPECIFIED_OFFSET + k for k in range(config.n_misspecified_seeds)],
        "chosen_prior": {"length_mm": prior[0], "angle_deg": prior[1]}, "hessian": HESSIAN,
        "recommendation": {"variant": choice, "prior_mm": prior[0], "prior_deg": prior[1]},
        "urdf": f"invcal/model/data/{URDF}", "tip_link": TIP_LINK, "joints": list(nominal.joint_names),
        "joint_units": list(nominal.joint_units), "lower": list(map(float, nominal.lower)),
        "upper": list(map(float, nominal.upper)), "training_lower": list(map(float, lo)),
        "training_upper": list(map(float, hi)), "equivalence_fraction": EQUIVALENCE_FRACTION,
    }, diagnostics=diagnostics,
        wall_time={"note": "seconds per fit (wall time): the only non-deterministic content of the study's files",
                   "fits": timing, "validation_fits_s": float(np.sum(val_seconds)),
                   "study_s": time.perf_counter() - t_start}))
    return files


def _fmt_ci(mean, lo, hi, digits=3, signed=False):
    f = f"{'+' if signed else ''}.{digits}f"
    if not np.isfinite(lo):
        return f"{mean:{f}}"
    return f"{mean:{f}} [{lo:{f}}, {hi:{f}}]"


def summarise(out, prior, config) -> object:
    """``generalisation.md`` from the CSV files: every number and every comparison computed."""
    df = pd.read_csv(out / "generalisation.csv")
    diff = pd.read_csv(out / "generalisation_differences.csv")
    val = pd.read_csv(out / "generalisation_validation.csv")
    n_seeds = df.seed.nunique()
    sim = config.simulation
    floor = np.sqrt(3.0) * sim.noise_mm

    def cell(variant, group, marker="all"):
        v = df[(df.variant == variant) & (df.group == group) & (df.marker == marker)]["position_rms_mm"]
        return _fmt_ci(*t_interval(v.to_numpy())) if v.notna().any() else "refused"

    def mean(variant, group, marker="all", col="position_rms_mm"):
        return float(df[(df.variant == variant) & (df.group == group) & (df.marker == marker)][col].mean())

    lines = ["# Generalisation of a calibration: a mobile manipulator and motion capture", "",
             (f"`python studies/generalisation.py` ({n_seeds} replicate seeds {df.seed.min()}-{df.seed.max()}, each "
              f"its own simulated robot; priors chosen on {val.seed.nunique()} separate validation seeds). "
              f"{config.n_training} training postures within the central {100 * config.training_fraction:.0f} % of "
              f"every joint's range, {sim.n_markers} markers, noise {sim.noise_mm:g} mm per coordinate (a 3-D RMS "
              f"floor of {floor:.3f} mm), backlash {sim.backlash_deg[0]:g}-{sim.backlash_deg[1]:g}° on "
              f"{', '.join(sim.backlash_joints)}. Held-out RMS (mm) of measured against predicted marker positions, "
              "mean over the seeds [95 % t-interval]:"), "",
             "| variant | training | repeated | new | out of range |", "|---|---|---|---|---|"]
    for v in FITS + ("truth",):
        lines.append(f"| `{v}` | " + " | ".join(cell(v, g) for g in GROUPS) + " |")
    lines += ["", "On marker m1 alone (the 1-marker fit measures only m1):", "",
              "| variant | training | repeated | new | out of range |", "|---|---|---|---|---|"]
    for v in ("full_1marker", "full", "truth"):
        lines.append(f"| `{v}` (m1) | " + " | ".join(cell(v, g, "m1") for g in GROUPS) + " |")

    score = validation_scores(val)
    by_group = val.groupby(["prior_mm", "prior_deg", "group"], sort=False)["position_rms_mm"].mean()
    cand = "; ".join(f"{m:g} mm / {d:g}°: {s:.4f} mm (new {by_group[m, d, 'new']:.4f}, out of range "
                     f"{by_group[m, d, 'out_of_range']:.4f})" for (m, d), s in score.items())
    ranked = score.sort_values()
    lead = float(ranked.iloc[1] - ranked.iloc[0]) if len(ranked) > 1 else float("nan")
    lines += ["", (f"**Prior.** Scored on the validation seeds (the mean held-out RMS over `new` and `out_of_range` "
                   f"postures), the candidate priors gave {cand}; the lowest, {prior[0]:g} mm and {prior[1]:g}° "
                   + (f"(ahead of the next by {lead:.4f} mm) " if np.isfinite(lead) else "")
                   + f"is `full_prior` above (the simulated errors' SDs: "
                   f"{sim.length_sd_mm:g} mm, {sim.angle_sd_deg:g}°).")]

    def said(row):
        m, lo, hi = row["mean_difference_mm"], row["ci95_low_mm"], row["ci95_high_mm"]
        if not np.isfinite(lo):
            return f"{m:+.3f} mm (too few seeds for an interval)"
        verdict = ("lower" if hi < 0 else "higher" if lo > 0 else "not distinguishable from zero")
        return f"{m:+.3f} mm [{lo:+.3f}, {hi:+.3f}], {verdict}"

    lines += ["", ("**Paired differences** (row minus baseline, held-out RMS, over the seeds; negative = the row "
                   "predicts better):"), ""]
    lines += ["| variant | baseline | marker | repeated | new | out of range |", "|---|---|---|---|---|---|"]
    for (v, b, m), part in diff.groupby(["variant", "baseline", "marker"], sort=False):
        by = part.set_index("group")
        lines.append(f"| `{v}` | `{b}` | {m} | " + " | ".join(said(by.loc[g]) for g in HELD_OUT) + " |")

    gap = {g: mean("full", g) - mean("truth", g) for g in HELD_OUT}
    worst = max(HELD_OUT, key=lambda g: gap[g])
    reg_new, full_new = mean("registration", "new"), mean("full", "new")
    lines += ["", f"**What generalises.** The nominal geometry with only the base and markers fitted predicts new "
              f"postures to {reg_new:.3f} mm; freeing every kinematic error brings this to {full_new:.3f} mm, "
              f"{full_new - mean('truth', 'new'):.3f} mm above the simulated truth's floor of "
              f"{mean('truth', 'new'):.3f} mm (noise and backlash). The gap to the floor of `full` is "
              + ", ".join(f"{gap[g]:.3f} mm on `{g}`" for g in HELD_OUT)
              + f": largest on `{worst}`. Its model error (predicted against the true noise- and backlash-free "
              f"positions) is {mean('full', 'new', col='model_error_rms_mm'):.3f} mm on new postures and "
              f"{mean('full', 'out_of_range', col='model_error_rms_mm'):.3f} mm out of range."]
    one = diff[(diff.variant == "full_1marker") & (diff.group == "new")].iloc[0]
    lines += ["", (f"**One marker or four.** On m1, `full` from one marker minus `full` from four: {said(one)} on new "
                   "postures.")]
    mis = pd.read_csv(out / "generalisation_misspecified.csv")
    errors = config.misspecified_errors
    lines += ["", (f"**Robots built worse than the prior** ({mis.seed.nunique()} more robots, errors of SD "
                   f"{errors[0]:g} mm and {errors[1]:g}°, the same protocol; held-out RMS, mean over the seeds "
                   "[95 % t-interval]):"), "", "| variant | new | out of range |", "|---|---|---|"]
    for v in FULL_FAMILY:
        cells = [_fmt_ci(*t_interval(mis[(mis.variant == v) & (mis.group == g)].position_rms_mm.to_numpy()))
                 for g in ("new", "out_of_range")]
        lines.append(f"| `{v}` | " + " | ".join(cells) + " |")
    choice, reason = recommend(df, mis)
    prior_text = (f" with a prior of {prior[0]:g} mm on lengths and {prior[1]:g}° on angles"
                  + (" as its shape, its scale estimated from the data" if choice == "full_prior_estimated" else "")
                  if choice in ("full_prior", "full_prior_estimated") else "")
    n_ok = (df[df.variant.isin(FITS + ("full_1marker",))].groupby(["seed", "variant"]).status.first()
            == "Solve_Succeeded")
    n_ok = pd.concat([n_ok, mis.groupby(["seed", "variant"]).status.first() == "Solve_Succeeded"])
    lines += ["", (f"**Recommended default for `invcal identify` on such data** (score: the mean of the held-out RMS "
                   f"on `new` and `out_of_range` postures, all markers): `{choice}`{prior_text}, because "
                   f"{reason}. {int(n_ok.sum())} of {n_ok.size} fits ended with `Solve_Succeeded`."), ""]
    path = out / "generalisation.md"
    atomic_write_text(path, "\n".join(lines))
    return path


COLOURS = {"registration": "#7f7f7f", "offsets": "#9467bd", "full": "#1f77b4", "full_prior": "#2ca02c",
           "full_prior_estimated": "#17becf",
           "full_1marker": "#ff7f0e", "truth": "#000000"}
LABELS = {"registration": "registration only", "offsets": "offsets", "full": "full", "full_prior": "full with prior",
          "full_prior_estimated": "full, prior scale estimated", "full_1marker": "full, 1 marker", "truth": "simulated truth (floor)"}


def plot(out):
    df = pd.read_csv(out / "generalisation.csv")
    fig, axes = figure(1, 2, height_in=3.4, gridspec_kw={"width_ratios": [3, 2]})
    panels = [(axes[0], FITS + ("truth",), "all", "all markers"), (axes[1], ("full_1marker", "full", "truth"), "m1",
                                                                    "marker m1 only")]
    x = np.arange(len(HELD_OUT))
    for ax, variants, marker, title in panels:
        width = 0.8 / len(variants)
        for k, v in enumerate(variants):
            stats = [t_interval(df[(df.variant == v) & (df.group == g) & (df.marker == marker)]
                                ["position_rms_mm"].dropna().to_numpy()) for g in HELD_OUT]
            m = np.array([s[0] for s in stats])
            err = np.array([[s[0] - s[1], s[2] - s[0]] for s in stats]).T
            err = np.where(np.isfinite(err), err, 0.0)
            label = LABELS[v] if (marker == "all" or v == "full_1marker") else None
            ax.errorbar(x - 0.4 + width * (k + 0.5), m, yerr=err, fmt="o", ms=4, capsize=2, color=COLOURS[v],
                        label=label)
        ax.set_xticks(x, [g.replace("_", " ") for g in HELD_OUT])
        ax.set_title(title)
        ax.set_xlabel("held-out postures")
    axes[0].set_yscale("log")
    axes[0].yaxis.set_major_locator(FixedLocator([0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]))
    axes[0].yaxis.set_major_formatter(ScalarFormatter())
    axes[0].yaxis.set_minor_formatter(NullFormatter())
    axes[0].set_ylabel("position RMS (mm): mean over seeds,\n95 % t-interval")
    handles, labels = [], []
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, 0.0))
    rect = (0.0, 0.02 + 0.065 * 2, 1.0, 1.0)
    return [save(fig, out / "generalisation.png", rect)]
