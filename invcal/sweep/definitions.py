"""The three sweeps: ``weights``, ``workspace`` and ``noise``.

Errors are reported on the data set's test poses (poses of the calibration
grid, as in the paper) and, in ``offgrid_position_mean_mm``, on poses drawn
uniformly within the grid's span, where the networks must interpolate (NaN
for the whole-workspace sample, which has no grid).

Every point of a sweep shares the simulated data set drawn from the sweep's
seed (common random numbers, so that settings are compared on the same
poses and the same noise draws, scaled); what is random per point (the
networks' initial weights) comes from the point's own seed sequence. Errors
are always those reached on the simulated true robot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..compensate.hopfield import Hopfield
from ..compensate.optimisation import BatchedOptimisation, KinematicCalibration
from ..evaluate.accuracy import evaluate
from ..identify.identification import PoseWeights, identify
from ..measure.area import CalibrationArea
from ..measure.datasets import study_dataset, workspace_dataset
from ..measure.paths import singular_path
from ..measure.simulation import SimulationConfig
from ..model.pose import orientation_error_deg, position_error_mm
from ..model.puma560 import puma560, puma560_actual
from ..study.pipeline import PAPER_HOPFIELD, calibrate


@dataclass(frozen=True)
class Sweep:
    name: str
    points: Callable  # points(quick) -> list of config dicts
    run_point: Callable  # run_point(config, seed, seed_sequence) -> list of row dicts
    description: str


# ------------------------------------------------------------------ weights
LAMBDAS = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
BALANCES = (1.0, 10.0, 100.0, 500.0)
IDENTIFICATION_BALANCES = (1.0, 10.0, 100.0, 500.0, 2000.0)


def weights_points(quick=False):
    lambdas = (0.0, 1e-2, 1.0) if quick else LAMBDAS
    balances = (1.0, 500.0) if quick else BALANCES
    pts = [{"kind": "hopfield", "balance_mm_per_rad": L, "lambda_mm2_per_rad2": lam}
           for L in balances for lam in lambdas]
    pts += [{"kind": "identification", "balance_mm_per_rad": L, "lambda_mm2_per_rad2": 0.0}
            for L in ((1.0, 500.0) if quick else IDENTIFICATION_BALANCES)]
    return pts


@functools.lru_cache(maxsize=2)
def _default_calibration(seed):
    """The default data set and its identifications, once per worker process."""
    return calibrate(study_dataset(seed), seed, methods=("before",))


def _summary(method, kind, config, where, pos, ori, dq):
    return {"kind": kind, "balance_mm_per_rad": config["balance_mm_per_rad"],
            "lambda_mm2_per_rad2": config["lambda_mm2_per_rad2"], "poses": where, "method": method,
            "position_mean_mm": float(np.mean(pos)), "position_max_mm": float(np.max(pos)),
            "orientation_mean_deg": float(np.mean(ori)), "orientation_max_deg": float(np.max(ori)),
            "max_correction_rad": float(np.max(np.abs(dq)))}


def weights_point(config, seed, seed_sequence):
    L = config["balance_mm_per_rad"]
    Q = PoseWeights(L).diagonal()
    cal = _default_calibration(seed)
    test = cal.data.subsets.test
    T, q0 = cal.data.desired[test], cal.data.q_nominal[test]
    rows = []
    if config["kind"] == "hopfield":
        lam = config["lambda_mm2_per_rad2"]
        nominal, actual = puma560(), puma560_actual()
        qs = singular_path(201)
        Ts = nominal.fk(qs)
        res = Hopfield(nominal, actual, Q=Q, Lam=lam, mu=PAPER_HOPFIELD["mu"]).compensate(Ts, qs)
        q = qs + np.nan_to_num(res.dq)
        rows.append(_summary("hopfield", "hopfield", config, "singular_path",
                             position_error_mm(Ts, actual.fk(q)), orientation_error_deg(Ts, actual.fk(q)), res.dq))
        res = Hopfield(nominal, cal.ident_paper.robot, Q=Q, Lam=lam, mu=PAPER_HOPFIELD["mu"]).compensate(T, q0)
        pos, ori = evaluate(cal.truth, T, res.q)
        rows.append(_summary("hopfield", "hopfield", config, "test_poses", pos, ori, res.dq))
        return rows
    ident = cal.data.measurements.subset(cal.data.subsets.identification)
    model = puma560().with_hayati()
    for method, frames in (("kinematic_calibration", False), ("kinematic_calibration_frames", True)):
        result = identify(model, ident, PoseWeights(L), frames=frames)
        if not result.success:
            raise RuntimeError(f"identification failed: {result.status}")
        comp = KinematicCalibration(result.robot).compensate(T, q0)
        pos, ori = evaluate(cal.truth, T, comp.q)
        rows.append(_summary(method, "identification", config, "test_poses", pos, ori, comp.dq))
        opt = BatchedOptimisation(result.robot, weights=PoseWeights(L)).compensate(T, q0, cal.data.measurements.T[test])
        pos, ori = evaluate(cal.truth, T, opt.q)
        rows.append(_summary("optimisation" + ("_frames" if frames else ""), "identification", config,
                             "test_poses", pos, ori, opt.dq))
    return rows


# ---------------------------------------------------------------- workspace
SCALES = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0)
WORKSPACE_METHODS = ("before", "kinematic_calibration", "optimisation", "hopfield", "pisigma", "hybrid")


def workspace_points(quick=False):
    base = {"area": "grid", "scale": 1.0, "training": 144, "hidden": 6, "hybrid_hidden": 2}
    if quick:
        return [dict(base, scale=0.5), base, dict(base, scale=3.0), dict(base, hidden=3, hybrid_hidden=6)]
    pts = [dict(base, scale=s) for s in SCALES] + [dict(base, area="workspace", scale=0.0)]
    pts += [dict(base, training=n) for n in (36, 72, 108)]
    pts += [dict(base, hidden=k, hybrid_hidden=k) for k in (1, 3, 4, 5, 7, 8)] + [dict(base, hidden=2),
                                                                                  dict(base, hybrid_hidden=6)]
    pts += [dict(base, scale=3.0, hidden=k, hybrid_hidden=k) for k in (2, 4, 8)]
    return pts


def _method_rows(cal, config, methods, extra, offgrid=None):
    """One row per method: errors on the test poses and, given ``(T, q0, measured)``, off the grid."""
    test = cal.data.subsets.test
    rows = []
    for method in methods:
        pos, ori = cal.errors(method, test)
        row = dict(extra)
        row.update(method=method, test_poses=int(test.size), position_mean_mm=float(pos.mean()),
                   position_sd_mm=float(pos.std(ddof=1)), position_max_mm=float(pos.max()),
                   orientation_mean_deg=float(ori.mean()), offgrid_position_mean_mm=float("nan"))
        if offgrid is not None:
            T, q0, measured = offgrid
            comp = cal.compensators[method]
            q = q0 if method == "before" else (comp.compensate(T, q0, measured).q if method == "optimisation"
                                              else comp.compensate(T, q0).q)
            row["offgrid_position_mean_mm"] = float(evaluate(cal.truth, T, q)[0].mean())
        rows.append(row)
    return rows


def _offgrid(data, seed):
    """The data set's test poses off the grid (drawn within the grid's span, measured once): ``(T, q0, measured)``."""
    i = data.subsets.test_offgrid
    return data.desired[i], data.q_nominal[i], data.measurements.T[i]


def workspace_point(config, seed, seed_sequence):
    if config["area"] == "workspace":
        data = workspace_dataset(seed)
    else:
        data = study_dataset(seed, area=CalibrationArea(scale=config["scale"]))
    training = data.subsets.training
    if config["training"] < training.size:
        training = np.sort(np.random.default_rng(seed_sequence).choice(training, config["training"], replace=False))
    cal = calibrate(data, seed_sequence, methods=WORKSPACE_METHODS, hidden=config["hidden"], training=training,
                    hybrid_hidden=config["hybrid_hidden"])
    extra = {"area": config["area"], "scale": config["scale"], "training": int(cal.training.size),
             "hidden": config["hidden"], "hybrid_hidden": config["hybrid_hidden"], "poses": len(data.desired)}
    offgrid = _offgrid(data, seed) if config["area"] == "grid" else None
    return _method_rows(cal, config, WORKSPACE_METHODS, extra, offgrid)


# -------------------------------------------------------------------- noise
def noise_points(quick=False):
    base = {"cmm_position_sigma_mm": 0.002, "nongeometric_factor": 1.0}
    if quick:
        return [dict(base, cmm_position_sigma_mm=0.0), base, dict(base, nongeometric_factor=2.0)]
    pts = [dict(base, cmm_position_sigma_mm=s) for s in (0.0, 0.002, 0.01, 0.05, 0.2)]
    pts += [dict(base, nongeometric_factor=f) for f in (0.0, 0.5, 2.0, 4.0)]
    return pts


def noise_config(config) -> SimulationConfig:
    """The default simulation with the point's noise and non-geometric magnitudes.

    The CMM's orientation noise follows its position noise as for a 100 mm
    cube (``σ_rot = σ_pos / 100 mm``); the factor multiplies the compliance
    (``1/k``) and the transmission error's amplitude.
    """
    c = SimulationConfig()
    f = config["nongeometric_factor"]
    stiffness = tuple(k / f if np.isfinite(k) and f > 0 else (np.inf if f == 0 else k)
                      for k in c.joint_stiffness_Nm_per_rad)
    return c.replace(cmm_position_sigma_mm=config["cmm_position_sigma_mm"],
                     cmm_orientation_sigma_rad=config["cmm_position_sigma_mm"] / 100.0,
                     joint_stiffness_Nm_per_rad=stiffness,
                     transmission_amplitude_rad=tuple(a * f for a in c.transmission_amplitude_rad))


def noise_point(config, seed, seed_sequence):
    data = study_dataset(seed, noise_config(config))
    cal = calibrate(data, seed_sequence, methods=WORKSPACE_METHODS)
    extra = {"cmm_position_sigma_mm": config["cmm_position_sigma_mm"],
             "nongeometric_factor": config["nongeometric_factor"]}
    rows = _method_rows(cal, config, WORKSPACE_METHODS, extra, _offgrid(data, seed))
    stats = cal.ident_paper.statistics()
    for row in rows:
        row["identification_residual_mm"] = stats["after_position_mm_mean"]
    return rows


SWEEPS = {
    "weights": Sweep("weights", weights_points, weights_point,
                     "Q (position/orientation balance L) and Λ of the Hopfield network, and Q of identification "
                     "and optimisation"),
    "workspace": Sweep("workspace", workspace_points, workspace_point,
                       "the calibration area from 0.25 x the paper's to the whole workspace; training poses; "
                       "hidden units"),
    "noise": Sweep("noise", noise_points, noise_point,
                   "measurement noise and the magnitude of the non-geometric errors"),
}
