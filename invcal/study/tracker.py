"""Beyond the paper: calibrating from a laser tracker (positions only, base and reflector unknown).

For each seed a tracker set-up is drawn (:func:`invcal.measure.simulation.tracker_setup`:
the tracker 2-4 m from the robot at a random orientation, the reflector
50-150 mm off the flange, noise 10 µm + 6 µm/m of range), the paper's
288 area poses are measured, 120 of them identify the D-H errors, the base
(6) and the reflector point (3) from the closed-form registration, and the
other 168 are predicted. Two robots:

* ``geometric``: the Table 2 geometry only, so the residual should be the
  tracker's noise and nothing else;
* ``full``: the default simulation (gravity sag, transmission error,
  repeatability), as a real robot would be.

Writes ``tracker_seeds.csv`` (per condition and seed: the identification
residual against the noise level, the held-out prediction error, the
identified base and reflector against the truth), ``tracker_parameters.csv``
(per identified parameter: the identified value minus the true one, mean and
SD over the seeds, and how many seeds identified it), ``tracker.md`` (the
summary) and ``tracker.json``.
"""

from __future__ import annotations

import numpy as np

from ..fileio import atomic_write_text
from ..identify.identification import identify
from ..measure.datasets import simulate_dataset
from ..measure.simulation import SimulationConfig, tracker_setup
from ..model.parameters import N_COLUMNS, link_columns
from ..model.puma560 import TABLE2_ERRORS, puma560
from ..model.rotations import rotation_angle
from .common import write_record, write_rows

CONDITIONS = ("geometric", "full")


def _config(condition, rng):
    config = tracker_setup(rng)
    if condition == "geometric":
        config = config.geometric_only().replace(tracker_sigma_mm=SimulationConfig.tracker_sigma_mm,
                                                 tracker_sigma_mm_per_m=SimulationConfig.tracker_sigma_mm_per_m)
    return config


def _dh_rows(model, robot, truth):
    """Identified minus true value of every D-H parameter (the layout's quantities)."""
    rows = []
    for i in range(model.n):
        for c, col in enumerate(link_columns(bool(model.hayati[i]))):
            quantity, unit = col.split("_")
            rows.append((f"link{i + 1}_{quantity}", unit, float(robot.parameter_table[i, c] - truth.parameter_table[i, c])))
    return rows


def run_seed(condition, seed):
    """One set-up, one identification; ``(summary dict, parameter rows)``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9]))
    config = _config(condition, rng)
    data = simulate_dataset(seed, config)
    meas = data.measurements
    ident = data.subsets.identification
    held = np.setdiff1d(np.arange(len(meas)), ident)
    model = puma560().with_hayati()
    res = identify(model, meas.subset(ident), frames=True)
    sim = data.robot
    c = sim.config
    q_id = meas.q[ident]
    ranges_m = np.linalg.norm(sim.measured_frame(q_id)[:, :3, 3], axis=1) / 1000.0
    sigma = c.tracker_sigma_mm + c.tracker_sigma_mm_per_m * ranges_m
    p = int(res.free.sum())
    noise_rms = float(np.sqrt(np.mean(3 * sigma**2) * (1 - p / (3 * len(ident)))))
    rms = float(np.sqrt(np.mean(np.sum(res.residuals[:, :3] ** 2, axis=1))))
    predicted = res.robot.fk(meas.q[held])[:, :3, 3]
    true_held = sim.measured_frame(meas.q[held])[:, :3, 3]  # noise-free, the mean over repeated moves
    err = np.linalg.norm(predicted - true_held, axis=1)
    B_true, X_true = sim.instrument_frame(), sim.tool()
    summary = {
        "condition": condition, "seed": seed, "success": bool(res.success), "status": res.status,
        "parameters": p, "dropped": " ".join(res.extra["dropped"]),
        "tracker_distance_mm": float(np.linalg.norm(c.base_position_mm)),
        "reflector_offset_mm": float(np.linalg.norm(c.tool_position_mm)),
        "registration_rms_mm": float(res.extra["registration"]["rms_mm"]),
        "residual_rms_mm": rms, "noise_rms_mm": noise_rms, "residual_over_noise": rms / noise_rms,
        "heldout_rms_mm": float(np.sqrt(np.mean(err**2))), "heldout_max_mm": float(err.max()),
        "base_position_error_mm": float(np.linalg.norm(res.robot.base[:3, 3] - B_true[:3, 3])),
        "base_rotation_error_deg": float(np.degrees(rotation_angle(res.robot.base[:3, :3].T @ B_true[:3, :3]))),
        "reflector_error_mm": float(np.linalg.norm(res.robot.tool[:3, 3] - X_true[:3, 3])),
    }
    free_dh = res.free[: N_COLUMNS * model.n]
    params = [(name, unit, value, bool(f))
              for (name, unit, value), f in zip(_dh_rows(model, res.robot, _true_hayati(sim, model)), free_dh)]
    return summary, params


def _true_hayati(sim, model):
    """The simulated true geometry in ``model``'s parameterisation (Hayati β where ``model`` has it).

    On a Hayati link the true chain has ``d`` and no ``β``; its parameter
    table is compared through the identified robot's table, so the true
    robot is expressed with the same columns: ``d`` kept, ``β = 0`` (the
    truth's exact parallelism is not a Hayati error).
    """
    true = sim.geometric
    return model._replace(a=true.a, d=true.d, alpha=true.alpha, theta_offset=true.theta_offset,
                          beta=np.where(model.hayati, 0.0, np.nan))


def compute(out, seed, quick=False):
    seeds = [seed + k for k in range(3 if quick else 10)]
    summaries, param_rows = [], []
    for condition in CONDITIONS:
        for s in seeds:
            summary, params = run_seed(condition, s)
            summaries.append(summary)
            param_rows += [{"condition": condition, "seed": s, "parameter": n, "unit": u, "identified_minus_true": v,
                            "free": f} for n, u, v, f in params]
    aggregated = []
    for condition in CONDITIONS:
        rows = [r for r in param_rows if r["condition"] == condition]
        for name in dict.fromkeys(r["parameter"] for r in rows):
            vals = np.array([r["identified_minus_true"] for r in rows if r["parameter"] == name and r["free"]])
            unit = next(r["unit"] for r in rows if r["parameter"] == name)
            aggregated.append({"condition": condition, "parameter": name, "unit": unit, "seeds_free": int(vals.size),
                               "mean": float(vals.mean()) if vals.size else float("nan"),
                               "sd": float(vals.std(ddof=1)) if vals.size > 1 else float("nan")})
    files = [write_rows(out / "tracker_seeds.csv", summaries), write_rows(out / "tracker_parameters.csv", aggregated)]
    files.append(_summary_md(out / "tracker.md", summaries, aggregated, seeds))
    files.append(write_record(out, "tracker", seed, {"quick": quick, "seeds": seeds, "conditions": list(CONDITIONS),
                                                      "simulation_defaults": SimulationConfig().to_dict()}))
    return files


def _summary_md(path, summaries, aggregated, seeds):
    def stat(condition, key, fmt="{:.4f}"):
        v = np.array([s[key] for s in summaries if s["condition"] == condition], dtype=float)
        return f"{fmt.format(v.mean())} ± {fmt.format(v.std(ddof=1) if v.size > 1 else 0.0)}"

    lines = ["# Calibrating from a laser tracker", "",
             f"`python studies/tracker.py` ({len(seeds)} seeds, {seeds[0]}-{seeds[-1]}): for each seed a tracker set-up "
             "is drawn (2-4 m away at a random orientation, reflector 50-150 mm off the flange, noise 10 µm + 6 µm/m), "
             "the 288 area poses measured as positions only, 120 identify the D-H errors with the base and the "
             "reflector point (27 parameters; the 6 D-H errors that duplicate the base and the reflector, d1, θ1 and the "
             "last link's four, are held at nominal by the frame convention and named in each identification's "
             "report), 168 are predicted. Mean ± SD over the seeds:", "",
             "| | geometric robot | full simulation |", "|---|---|---|"]
    for label, key, fmt in [
        ("identification residual RMS (mm)", "residual_rms_mm", "{:.4f}"),
        ("tracker noise, expected residual RMS (mm)", "noise_rms_mm", "{:.4f}"),
        ("residual / noise", "residual_over_noise", "{:.3f}"),
        ("held-out positions, RMS error (mm)", "heldout_rms_mm", "{:.4f}"),
        ("held-out positions, max error (mm)", "heldout_max_mm", "{:.4f}"),
        ("identified base position error (mm)", "base_position_error_mm", "{:.3f}"),
        ("identified base rotation error (deg)", "base_rotation_error_deg", "{:.4f}"),
        ("identified reflector position error (mm)", "reflector_error_mm", "{:.3f}"),
        ("closed-form registration RMS before identification (mm)", "registration_rms_mm", "{:.3f}"),
    ]:
        lines.append(f"| {label} | {stat('geometric', key, fmt)} | {stat('full', key, fmt)} |")
    ok = all(s["success"] for s in summaries)
    geo = {r["parameter"]: r for r in aggregated if r["condition"] == "geometric"}
    widest = sorted((r for r in geo.values() if r["seeds_free"] > 1), key=lambda r: -abs(r["sd"]))[:5]
    lines += ["", f"Every identification {'succeeded' if ok else 'did NOT succeed (see tracker_seeds.csv)'}. On the "
              "geometric robot the residual is the tracker's noise (ratio near 1) and the held-out positions are "
              "predicted to about the noise level: nothing but noise is left. On the full simulation the residual is "
              "the non-geometric errors that no D-H model holds, as with the CMM.", "",
              "The identified parameters' spread over the seeds (identified minus true, geometric robot; every "
              "parameter in `tracker_parameters.csv`), widest five:", "",
              "| parameter | unit | seeds identified | mean | SD |", "|---|---|---|---|---|"]
    lines += [f"| {r['parameter']} | {r['unit']} | {r['seeds_free']} | {r['mean']:.3g} | {r['sd']:.3g} |" for r in widest]
    lines += ["", "Of each redundant pair (the base's z and d1, the base's yaw and θ1, the reflector point and the "
              "last link's a, d, α, θ) the frame convention holds the D-H parameter at nominal and the base or the "
              "reflector carries the difference, whatever the order of the measurements: the identified base is the "
              "frame in which the nominal first link is exact, i.e. the true base moved by the true Δd1 along and Δθ1 "
              f"about z0 ({abs(TABLE2_ERRORS[0, 1]):.3f} mm and {1e3 * abs(TABLE2_ERRORS[0, 3]):.3g} mrad, "
              f"{np.degrees(abs(TABLE2_ERRORS[0, 3])):.3f}°: the base errors above on the geometric robot; on the full "
              "simulation the base also takes up part of the non-geometric errors), and the reflector point is the "
              "true one seen from the nominal last link (moved by that link's true errors: the reflector errors "
              "above). What the model predicts "
              "(the held-out rows) does not depend on the convention. Likewise link 2 carries Hayati's β with d2 "
              f"fixed, so d3 carries the true Δd2 ({TABLE2_ERRORS[1, 1]:.3f} mm) as well.", ""]
    atomic_write_text(path, "\n".join(lines))
    return path
