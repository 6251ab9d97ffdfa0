"""Hyper-parameters chosen on validation poses of tuning seeds only (``studies/tuning.py``).

Every hyper-parameter of the reported compensators is chosen here, on the
validation poses (:func:`invcal.measure.datasets.study_dataset`: the 44 grid
poses neither trained nor tested on, and 100 poses drawn within the grid's
span) of the robots of :data:`~invcal.study.pipeline.TUNING_SEEDS`, which no
reported table or figure uses. The criterion ``validation_mm`` is the mean
over those 144 poses of the pose error on the true robot,
``sqrt(|Δp|² + (L |Δr|)²)`` with ``L = CRITERION_MM_PER_RAD`` (100 mm/rad:
the position error of a point 100 mm from the flange, a typical tool, at
most), a single number that counts both; its two parts are written beside it (``validation_position_mm``,
``validation_orientation_deg``). The chosen candidate is the one with the
lowest mean of ``validation_mm`` over the tuning seeds.

What is tuned, in three stages (the candidates in :func:`candidates`):

1. ``optimisation``: the balance ``L`` of the ``Q`` of our identification,
   whose model the optimisation (eq. 5) uses for Table 3's ``optimisation``
   and every network's training targets (the optimisation's own ``Q`` does
   not change its solution: six joints, a reachable target);
2. with that ``L``:

* ``kinematic_calibration_frames``, ``compliance``: the balance ``L`` of the
  identification's ``Q``;
* ``pisigma_ridge``: its weight decay;
* ``polynomial_all``: total degree and ridge;
* ``gp``: the kernel family (its length scales and noise are fitted by
  marginal likelihood in each fit);
* ``mlp``: hidden layers and weight decay;
3. ``hybrid``: on the better of the two model-based baselines (lower
   validation error with its chosen ``L``), its network's summing units
   (``0``: no network, the model alone, so the tuning can decline the
   network) and weight decay;
* ``hopfield_tuned`` (Figs. 7-9): ``Λ``, on a validation path through the
  wrist singularity of each tuning robot (random arm joints, θ5 from -45° to
  45°; ``validation_mm`` the same pose-error criterion along it, with every
  step applied as computed, as Figs. 7-9 draw them).

Not tuned, because they are the paper's settings: ``pisigma`` and
``pisigma_lms`` (6 units, no weight decay), Hopfield and Newton-Raphson of
Table 3, the paper's identification (``Q = I``).

Writes ``tuning.csv`` (``seed, parameter, candidate, validation_mm, chosen,
validation_position_mm, validation_orientation_deg``) and ``tuning.json``. Not part of ``invcal reproduce``: the reporting studies
read the chosen values from ``tuning.csv`` (:func:`read_tuned`).
"""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

import numpy as np

from ..compensate.hopfield import Hopfield
from ..measure.datasets import study_dataset
from ..model.pose import orientation_error_deg, position_error_mm
from ..model.puma560 import puma560
from . import pipeline
from .common import parallel_map, write_record, write_rows

COLUMNS = ("seed", "parameter", "candidate", "validation_mm", "chosen")
#: Tuned one after another: the training targets use the chosen optimisation ``L``; the hybrid the better
#: model-based baseline with its chosen ``L``.
STAGES = (("optimisation",), ("kinematic_calibration_frames", "compliance", "pisigma_ridge", "polynomial_all",
                              "gp", "mlp", "hopfield_tuned"), ("hybrid",))
#: The criterion's weight of orientation (mm/rad): a tool point 100 mm from the flange.
CRITERION_MM_PER_RAD = 100.0


def candidates(quick=False) -> dict:
    """``{parameter: [dict of Tuned fields, ...]}``, the candidates of every tuned method."""
    # each grid reaches past the chosen value on both sides, or the choice at its end is on a plateau
    # (tests/test_pose_sets.py::test_committed_tuning_choices_are_inside_their_grids)
    L = (10.0, 50.0, 500.0) if quick else (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 2000.0)
    ridges = (0.03, 0.3) if quick else (1e-3, 3e-3, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
    grid = {
        "optimisation": [{"optimisation_L": v} for v in L],
        "kinematic_calibration_frames": [{"kinematic_calibration_frames_L": v} for v in L],
        "compliance": [{"compliance_L": v} for v in L],
        "pisigma_ridge": [{"pisigma_ridge": v} for v in ridges],
        "polynomial_all": [{"polynomial_order": k, "polynomial_ridge": r}
                           for k in ((2, 3) if quick else (1, 2, 3, 4, 5))
                           for r in ((0.0, 1e-2) if quick else (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0))],
        "gp": [{"gp_kernel": k} for k in (("rbf", "matern52") if quick else ("rbf", "matern32", "matern52"))],
        "mlp": [{"mlp_hidden": h, "mlp_alpha": a}
                for h in (((16,),) if quick else ((16,), (32,), (64,), (128,), (256,), (32, 32), (64, 64), (128, 128)))
                for a in ((1e-2, 1.0) if quick else (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0))],
        "hopfield_tuned": [{"hopfield_lambda": v}
                           for v in ((1e-3, 1e-2, 1e-1) if quick else
                                     (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5))],
    }
    # the base is fixed in stage 3 (the better model-based baseline); no network has no ridge
    grid["hybrid"] = [{"hybrid_hidden": 0, "hybrid_ridge": 0.0}] + [
        {"hybrid_hidden": h, "hybrid_ridge": r} for h in ((2,) if quick else (1, 2, 4, 6)) for r in ridges]
    return grid


def _format(value) -> str:
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    return repr(value) if isinstance(value, float) else str(value)


def candidate_label(values: dict) -> str:
    """``"field=value field=value"``: a candidate as written in ``tuning.csv`` (tuples as ``32x32``)."""
    return " ".join(f"{k}={_format(v)}" for k, v in values.items())


def parse_candidate(label: str) -> dict:
    """Inverse of :func:`candidate_label`, typed by :class:`~invcal.study.pipeline.Tuned`'s defaults."""
    default = pipeline.Tuned()
    values = {}
    for item in label.split():
        key, sep, text = item.partition("=")
        if not sep or not hasattr(default, key):
            raise ValueError(f"{item!r} is not 'name=value' with a hyper-parameter name")
        kind = type(getattr(default, key))
        if kind is tuple:
            values[key] = tuple(int(v) for v in text.split("x"))
        elif kind is bool:
            values[key] = text == "True"
        else:
            values[key] = kind(text)
    return values


def validation_path(seed, count=41):
    """Joints ``(count, 6)`` of a path through the wrist singularity for a tuning seed, and its true robot.

    Joints 1-4 and 6 drawn uniformly within ±60° of the figure's path (``q = (π/2, -π/2, π/4, π/4, θ5,
    0)``), θ5 from -45° to 45°; the robot is the nominal one with the tuning robot's D-H errors.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 79]))
    q = np.array([np.pi / 2, -np.pi / 2, np.pi / 4, np.pi / 4, 0.0, 0.0]) + rng.uniform(-1, 1, 6) * np.radians(60)
    path = np.tile(q, (count, 1))
    path[:, 4] = np.linspace(-np.pi / 4, np.pi / 4, count)
    actual = puma560().with_errors(np.array(pipeline.seed_config(seed).geometric_errors))
    return path, actual


def _hopfield_scores(seed, options):
    nominal = puma560()
    q0, actual = validation_path(seed)
    T = nominal.fk(q0)
    scores = []
    for values in options:
        comp = Hopfield(nominal, actual, Q=pipeline.PAPER_HOPFIELD["Q"], Lam=values["hopfield_lambda"],
                        mu=pipeline.PAPER_HOPFIELD["mu"])
        res = comp.compensate(T, q0)
        q = q0 + np.nan_to_num(res.dq, nan=0.0)
        scores.append(_scores(position_error_mm(T, actual.fk(q)), orientation_error_deg(T, actual.fk(q))))
    return scores


def _scores(pos_mm, ori_deg) -> tuple:
    """``(validation_mm, position mean mm, orientation mean deg)`` of per-pose errors."""
    pose = np.sqrt(pos_mm**2 + (CRITERION_MM_PER_RAD * np.radians(ori_deg)) ** 2)
    return float(np.mean(pose)), float(np.mean(pos_mm)), float(np.mean(ori_deg))


def _validation(cal, method) -> tuple:
    data = cal.data
    index = np.concatenate([data.subsets.validation, data.subsets.validation_offgrid])
    return _scores(*cal.errors(method, index))


def tune_seed(seed, quick, stage, base: pipeline.Tuned) -> list:
    """Rows of ``tuning.csv`` for one tuning seed and one stage (without ``chosen``)."""
    data = study_dataset(seed, pipeline.seed_config(seed))
    rows = []
    prep = None if stage == 0 else pipeline.prepare(data, seed, quick, optimisation_L=base.optimisation_L)
    model = None  # stage 3: the hybrid's model-based part, built once per seed with its chosen L
    for parameter in STAGES[stage]:
        options = candidates(quick)[parameter]
        if parameter == "hopfield_tuned":
            scores = _hopfield_scores(seed, options)
        else:
            scores = []
            for values in options:
                tuned = base.replace(**values)
                if parameter == "optimisation":  # the targets change with L: prepared per candidate
                    prep = pipeline.prepare(data, seed, quick, optimisation_L=tuned.optimisation_L)
                reuse = {}
                if parameter == "hybrid":
                    if model is None:
                        model = pipeline.build(prep, (tuned.hybrid_base,), tuned).compensators[tuned.hybrid_base]
                    reuse = {tuned.hybrid_base: model}
                cal = pipeline.build(prep, (parameter,), tuned, reuse=reuse)
                scores.append(_validation(cal, parameter))
        rows += [{"seed": seed, "parameter": parameter, "candidate": candidate_label(v), "validation_mm": sc[0],
                  "validation_position_mm": sc[1], "validation_orientation_deg": sc[2]}
                 for v, sc in zip(options, scores)]
    return rows


def _chosen_mean(rows, parameter) -> float:
    """Mean ``validation_mm`` over the seeds of ``parameter``'s chosen candidate (rows with ``chosen``)."""
    return float(np.mean([r["validation_mm"] for r in rows if r["parameter"] == parameter and r["chosen"]]))


def better_model(means: dict) -> str:
    """The model-based baseline the hybrid is built on: the lower mean validation error of its chosen setting."""
    return min(pipeline.MODEL_BASELINES, key=lambda m: means[m])


def choose(rows) -> dict:
    """``{parameter: candidate label}``: the lowest mean ``validation_mm`` over the seeds (first on a tie)."""
    chosen = {}
    for parameter in dict.fromkeys(r["parameter"] for r in rows):
        mean = {}
        for r in rows:
            if r["parameter"] == parameter:
                mean.setdefault(r["candidate"], []).append(r["validation_mm"])
        chosen[parameter] = min(mean, key=lambda c: (np.mean(mean[c]) if np.all(np.isfinite(mean[c])) else np.inf))
    return chosen


def compute(out, seed=None, quick=False, seeds=pipeline.TUNING_SEEDS, workers=None):
    """Tune every hyper-parameter on ``seeds``; writes ``tuning.csv`` and ``tuning.json``."""
    seeds = tuple(seeds[:2] if quick else seeds)
    reported = set(pipeline.REPORT_SEEDS) | {pipeline.PAPER_SEED}
    if reported & set(seeds):
        raise ValueError(f"tuning seeds {sorted(reported & set(seeds))} are reported seeds")
    workers = min(len(seeds), os.cpu_count() or 1) if workers is None else workers
    tuned, rows = pipeline.Tuned(), []
    for stage in range(len(STAGES)):
        total = sum(len(candidates(quick)[p]) for p in STAGES[stage])
        print(f"tuning stage {stage + 1}/{len(STAGES)}: {', '.join(STAGES[stage])} ({total} candidates) on seeds "
              f"{', '.join(map(str, seeds))}, {workers} process(es) ...", file=sys.stderr, flush=True)
        stage_rows = [r for part in parallel_map(tune_seed, [(s, quick, stage, tuned) for s in seeds], workers) for r in part]
        chosen = choose(stage_rows)
        for label in chosen.values():
            tuned = tuned.replace(**parse_candidate(label))
        # the columns in COLUMNS' order, then the criterion's two parts
        stage_rows = [{**{k: r[k] for k in COLUMNS if k != "chosen"}, "chosen": r["candidate"] == chosen[r["parameter"]],
                       **{k: v for k, v in r.items() if k not in COLUMNS}} for r in stage_rows]
        rows += stage_rows
        if "compliance" in STAGES[stage]:  # the hybrid is built on the better model-based baseline
            tuned = tuned.replace(hybrid_base=better_model(
                {m: _chosen_mean(stage_rows, m) for m in pipeline.MODEL_BASELINES}))
    out = Path(out)
    return [write_rows(out / "tuning.csv", rows),
            write_record(out, "tuning", list(seeds), {"quick": quick, "tuning_seeds": list(seeds),
                                                     "report_seeds": list(pipeline.REPORT_SEEDS),
                                                     "paper_seed": pipeline.PAPER_SEED,
                                                     "criterion": "mean pose error sqrt(|dp|^2 + (L |dr|)^2) on the validation poses, L = "
                                                                  f"{CRITERION_MM_PER_RAD:g} mm/rad",
                                                     "hybrid_base": tuned.hybrid_base,
                                                     "candidates": {k: [candidate_label(v) for v in c]
                                                                    for k, c in candidates(quick).items()},
                                                     "chosen": tuned.to_dict()})]


class TuningFileError(ValueError):
    """A ``tuning.csv`` that cannot be read (the message names file, row and column)."""


def read_tuned(path) -> pipeline.Tuned:
    """The hyper-parameters chosen in ``tuning.csv`` (or in ``<folder>/tuning.csv`` when given a folder).

    Raises
    ------
    FileNotFoundError
        No such file; the message says how to make it.
    TuningFileError
        A missing column, a bad value, a parameter with no or several chosen candidates, or a tuning
        seed that is also a reported seed.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "tuning.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no tuning file; make it with `python studies/tuning.py --out "
                                f"{path.parent}` (a few minutes), or give --tuning FILE")
    reported = set(pipeline.REPORT_SEEDS) | {pipeline.PAPER_SEED}
    chosen, scores = {}, {}  # per parameter: the chosen candidate, and its validation_mm per seed
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise TuningFileError(f"{path}: no column {missing[0]!r} (need {', '.join(COLUMNS)})")
        for k, row in enumerate(reader, start=2):
            try:
                seed = int(row["seed"])
            except ValueError:
                raise TuningFileError(f"{path}, row {k}, column 'seed': {row['seed']!r} is not an integer") from None
            if seed in reported:
                raise TuningFileError(f"{path}, row {k}, column 'seed': {seed} is a reported seed; hyper-parameters "
                                      "must be tuned on tuning seeds only")
            flag = row["chosen"].strip().lower()
            if flag not in ("true", "false"):
                raise TuningFileError(f"{path}, row {k}, column 'chosen': {row['chosen']!r} is not true or false")
            if flag == "true":
                try:
                    parse_candidate(row["candidate"])
                except ValueError as exc:
                    raise TuningFileError(f"{path}, row {k}, column 'candidate': {exc}") from None
                previous = chosen.setdefault(row["parameter"], row["candidate"])
                if previous != row["candidate"]:
                    raise TuningFileError(f"{path}, row {k}, column 'chosen': a second chosen candidate for "
                                          f"{row['parameter']!r} ({row['candidate']!r}, after {previous!r})")
                try:
                    scores.setdefault(row["parameter"], []).append(float(row["validation_mm"]))
                except ValueError:
                    raise TuningFileError(f"{path}, row {k}, column 'validation_mm': {row['validation_mm']!r} is "
                                          "not a number") from None
    tuned = pipeline.Tuned()
    for label in chosen.values():
        tuned = tuned.replace(**parse_candidate(label))
    if all(m in scores for m in pipeline.MODEL_BASELINES):
        tuned = tuned.replace(hybrid_base=better_model({m: float(np.mean(scores[m])) for m in pipeline.MODEL_BASELINES}))
    return tuned


def main(argv=None):
    """``python studies/tuning.py [--out results] [--quick] [--workers N]``."""
    import argparse

    p = argparse.ArgumentParser(description="Tune every hyper-parameter on validation poses of the tuning seeds "
                                            f"{', '.join(map(str, pipeline.TUNING_SEEDS))}.")
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--quick", action="store_true", help="reduced size, for tests")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per seed, up to the cores)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in compute(out, quick=args.quick, workers=args.workers):
        print(f"wrote {path}")


def run_tuned(out, seed, quick=False) -> pipeline.Calibration:
    """:func:`pipeline.run` of ``seed`` with the hyper-parameters of ``<out>/tuning.csv`` (cached)."""
    return pipeline.run(seed, quick, read_tuned(out))


def chosen_scores(path) -> dict:
    """``{parameter: (candidate, mean validation_mm over the tuning seeds)}`` of the chosen candidates."""
    import pandas as pd

    path = Path(path)
    df = pd.read_csv(path / "tuning.csv" if path.is_dir() else path)
    part = df[df.chosen.astype(str).str.lower() == "true"]
    return {p: (g.candidate.iloc[0], float(g.validation_mm.mean())) for p, g in part.groupby("parameter", sort=False)}


def best_baseline(path) -> str:
    """The practitioner's baseline with the lowest validation error on the tuning seeds (its chosen setting)."""
    scores = chosen_scores(path)
    return min(pipeline.MODEL_BASELINES + pipeline.LEARNED_BASELINES, key=lambda m: scores[m][1])
