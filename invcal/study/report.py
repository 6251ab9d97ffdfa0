"""``REPORT.md``: every table and figure of the paper beside ours, read from the study outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..compensate.base import MAX_CORRECTION_RAD
from ..fileio import atomic_write_text
from .explain import check_lines, explanation_lines
from .report_seeds import crosscheck_lines, protocol_lines, seeds_lines, tuning_lines
from .table3 import PAPER_TABLE3
from .table4 import DRIFT_POSITION_MM, PAPER_TABLE4


def _f(x, digits=3):
    if x == "" or x is None or (isinstance(x, float) and np.isnan(x)):
        return "–"
    return f"{x:.{digits}f}" if abs(x) >= 10 ** -digits or x == 0 else f"{x:.2g}"


def _table3(out):
    t3 = pd.read_csv(out / "table3.csv").set_index(["method", "metric"])
    lines = ["| method | paper position mean / SD / max (mm) | ours | paper orientation mean / SD / max (deg) | ours |",
             "|---|---|---|---|---|"]
    for method in t3.index.get_level_values(0).unique():
        p = t3.loc[(method, "position_mm")]
        o = t3.loc[(method, "orientation_deg")]
        paper = PAPER_TABLE3.get(method)
        pp = " / ".join(_f(v, 4) for v in paper[0]) if paper else "–"
        po = " / ".join(_f(v, 4) for v in paper[1]) if paper else "–"
        lines.append(f"| `{method}` | {pp} | {_f(p['mean'], 4)} / {_f(p['sd'], 4)} / {_f(p['max'], 4)} | {po} | "
                     f"{_f(o['mean'], 4)} / {_f(o['sd'], 4)} / {_f(o['max'], 4)} |")
    return "\n".join(lines), t3


def drift_lines(out) -> list:
    """REPORT.md's Table 4 paragraph, computed from ``table4_drift.csv``: the drift's size is chosen, not measured."""
    df = pd.read_csv(out / "table4_drift.csv")
    size = float(np.linalg.norm(DRIFT_POSITION_MM))
    at = {m: float(v) for m, v in df[np.isclose(df.drift_mm, df.drift_mm.iloc[(df.drift_mm - size).abs().argmin()])]
          .set_index("method").position_mean_mm.items()}
    zero = df[df.drift_mm == 0.0].set_index("method").position_mean_mm
    top = df[df.drift_mm == df.drift_mm.max()].set_index("method").position_mean_mm
    compensated = [m for m in zero.index if m != "before"]
    best0 = min(compensated, key=lambda m: zero[m])
    return [
        f"**The drift's size ({size:.1f} mm) was chosen so that the compensations land near the paper's Table 4"
        " (1.25-1.58 mm); it is a free parameter of this scenario, not something the simulation or the paper"
        " measured.** The sweep (`table4_drift.csv`, `table4_drift.png`; its own noise draws, the same at every"
        " size, so its values differ slightly from the table's) shows what it decides: with no drift the"
        f" best compensation (`{best0}`) reaches {zero[best0]:.3f} mm and the worst (`{max(compensated, key=lambda m: zero[m])}`)"
        f" {max(zero[m] for m in compensated):.3f} mm; at {size:.1f} mm they lie between"
        f" {min(at[m] for m in compensated):.3f} and {max(at[m] for m in compensated):.3f} mm; at"
        f" {df.drift_mm.max():g} mm between {min(top[m] for m in compensated):.3f} and"
        f" {max(top[m] for m in compensated):.3f} mm. A drift of the set-up is one explanation the paper offered"
        " for its smaller real-world gains; this study shows the size of drift that would produce them, not that"
        " one occurred.",
        "",
        "![Table 4's drift swept](table4_drift.png)",
    ]


def planning_lines(out) -> list:
    """The section on planning the measurement (``planning*.csv``, :mod:`invcal.study.planning`)."""
    from . import planning

    summary = pd.read_csv(out / "planning_summary.csv").to_dict("records")
    rows = pd.read_csv(out / "planning.csv").to_dict("records")
    reach = pd.read_csv(out / "planning_reach.csv").to_dict("records")
    designs = pd.read_csv(out / "planning_designs.csv").to_dict("records")
    record = json.loads((out / "planning.json").read_text())["config"]
    gaps = [d["relaxation_gap_relative"] for d in designs]
    region_gaps = [d["relaxation_gap_region_relative"] for d in designs]
    return [
        "## Beyond the paper: which poses to measure, and how many",
        "",
        f"`studies/planning.py` (`planning.png`, `planning_summary.csv`): {len(record['poses'])} pose counts K from "
        f"{min(record['poses'])} to {max(record['poses'])}, chosen four ways in the joint box the paper's grid spans: "
        f"planned (`invcal plan`'s I-optimal design from {record['candidates']} candidates, on the nominal robot), "
        "random (uniform in the box), K of the candidates' three-level rows at random, and K of the paper's grid; "
        f"each measured on {record['robots']} simulated robots with random geometric errors (random, level and grid "
        "designs drawn afresh for each), identified with the base and tool, and scored on "
        f"{record['held_out']} held-out poses uniform in the box, against the noise-free truth. CMM: "
        f"{record['cmm_sigma_mm'] * 1e3:g} µm and {record['cmm_sigma_rad'] * 1e3:g} mrad of noise; tracker: positions "
        f"only, {record['tracker_sigma_mm'] * 1e3:g} µm + {record['tracker_sigma_mm_per_m'] * 1e3:g} µm/m. The "
        f"relaxation's relative Kiefer-Wolfowitz gap is at most {max(gaps):.1g} over the candidates and "
        f"{max(region_gaps):.1g} against {designs[0]['fresh_region_poses']} fresh poses of the box "
        "(`planning_designs.csv`). The grid fills only a correlated part of the box, so it is scored partly outside "
        "its own distribution.",
        "",
        *planning.findings(summary, rows, reach, designs),
        "",
    ]


def write_report(out: Path, seed: int, seconds: dict, quick: bool) -> Path:
    out = Path(out)
    t2r = pd.read_csv(out / "table2_residuals.csv")
    t2s = pd.read_csv(out / "table2_solvers.csv")
    t2t = pd.read_csv(out / "table2_timing.csv").set_index("run")
    t2i = pd.read_csv(out / "table2_identifiability.csv").set_index("parameterisation")
    t2 = pd.read_csv(out / "table2.csv")
    table3_md, t3 = _table3(out)
    off = pd.read_csv(out / "table3_offgrid.csv").set_index(["method", "metric"])
    t4 = pd.read_csv(out / "table4.csv").set_index(["scenario", "method"])
    f4 = pd.read_csv(out / "fig4_learning_curves.csv")
    f6 = pd.read_csv(out / "fig6_trajectory.csv")
    f6t = pd.read_csv(out / "fig6_timing.csv").set_index("mode")
    f79 = pd.read_csv(out / "fig7_9.csv")
    f79_lambda = json.loads((out / "fig7_9.json").read_text())["config"]["tuned_lambda"]
    cost = pd.read_csv(out / "cost.csv")
    sim = json.loads((out / "table3.json").read_text())["config"]
    offgrid_count = sim["offgrid_poses"]

    def ident(run, points, phase, metric="position_mm"):
        row = t2r[(t2r.run == run) & (t2r.points == points) & (t2r.phase == phase) & (t2r.metric == metric)]
        return float(row["mean"].iloc[0])

    def pos(method, col="mean"):
        return float(t3.loc[(method, "position_mm")][col])

    def ori(method, col="mean"):
        return float(t3.loc[(method, "orientation_deg")][col])

    solver = t2s.set_index("run")
    before_id = ident("ipopt_hayati_paper_q", "identification", "before")
    after_paper = ident("ipopt_hayati_paper_q", "identification", "after")
    after_ours = ident("ipopt_hayati", "identification", "after")
    after_frames = ident("ipopt_hayati_frames", "identification", "after")
    after_frames_ori = ident("ipopt_hayati_frames", "identification", "after", "orientation_deg")
    after_paper_ori = ident("ipopt_hayati_paper_q", "identification", "after", "orientation_deg")
    lin = solver.loc["linear_dh_full"]
    final_lms = f4[(f4.training == "lms") & (f4.epoch == f4[f4.training == "lms"].epoch.max())].set_index("joint").rms_deg
    final_lm = f4[(f4.training == "lm") & (f4.epoch == f4[f4.training == "lm"].epoch.max())].set_index("joint").rms_deg
    near = f79[(f79.theta5_rad.abs() < 0.1) & (f79.theta5_rad != 0)]
    far = f79[f79.theta5_rad.abs() > 0.5]

    def path_stat(frame, method, col, how="max"):
        v = frame[frame.method == method][col]
        return float(getattr(v, how)())

    def refused(method):
        part = f79[f79.method == method]
        return int((~part.status.isin(["ok", "converged"])).sum())

    opt_missed = float(f79[(f79.method == "optimisation") & ~f79.status.isin(["ok", "converged"])].position_mm.max())
    ori_far = {m: path_stat(far, m, "orientation_deg", "mean") for m in ("before", "hopfield", "hopfield_tuned")}
    f5 = pd.read_csv(out / "fig5_sorted.csv")
    ranked = {m: f5[f5.method == m].sort_values("rank").position_mm.to_numpy() for m in f5.method.unique()}
    between = bool(np.all((ranked["pisigma"] <= ranked["before"]) & (ranked["pisigma"] >= ranked["optimisation"])))
    cost_b = cost[cost["mode"] == "batch"].set_index("method").us_per_point
    cost_s = cost[cost["mode"] == "single_pose"].set_index("method").us_per_point
    cost_r = cost[cost["mode"] == "realtime"].set_index("method").us_per_point
    cfg = sim["simulation"]
    lines = [
        "# invcal: reproduction of Zhong, Lewis & N-Nagy (1996)",
        "",
        f"Generated by `invcal reproduce --seed {seed}`{' --quick (reduced sizes: not the numbers to quote)' if quick else ''}"
        f" in {sum(seconds.values()):.0f} s. Every number below is read from the CSV files beside this report;"
        " `results/README.md` says which script writes which file. Timings vary from run to run; all other"
        " numbers are reproduced exactly by the same seed.",
        "",
        "## The simulated robot",
        "",
        "The paper's robot is a real Puma 560; ours is simulated, and a simulation is only honest if the true robot"
        " differs from every D-H model. Ours (`invcal.measure.simulation.SimulationConfig`):",
        "",
        "| effect | setting |",
        "|---|---|",
        "| geometric errors | Table 2 of the paper |",
        f"| gravity compliance, joints 2 and 3 | stiffness {cfg['joint_stiffness_Nm_per_rad'][1]:g} and "
        f"{cfg['joint_stiffness_Nm_per_rad'][2]:g} N m/rad; link masses of Armstrong et al. (1986), a "
        f"{cfg['body_masses_kg'][3]:g} kg cube |",
        f"| transmission error | {cfg['transmission_amplitude_rad'][0] * 1e3:g} mrad, "
        f"{cfg['transmission_cycles_per_rev'][0]:g} cycle per revolution, every joint |",
        f"| measuring frame registration | {np.linalg.norm(cfg['base_position_mm']):.2f} mm, "
        f"{np.degrees(np.linalg.norm(cfg['base_rotvec_rad'])):.3f}° |",
        f"| cube misalignment on the flange | {np.degrees(np.linalg.norm(cfg['tool_rotvec_rad'])):.2f}° |",
        f"| repeatability | {cfg['repeatability_sigma_rad'] * 1e6:g} µrad per joint per move |",
        f"| CMM noise | {cfg['cmm_position_sigma_mm'] * 1e3:g} µm, {cfg['cmm_orientation_sigma_rad'] * 1e6:g} µrad |",
        "",
        "Tuned to the paper: the stiffness, the registration error and the cube's misalignment, chosen when the"
        " identification poses were grid poses (as the paper's) so that the paper's protocol gave its 'before'"
        " errors (Table 3) and its 0.50 mm identification residual; with the identification poses now drawn"
        f" off the grid, disjoint from the test poses, the residual is {after_paper:.2f} mm (Table 2). Chosen"
        " for the physics, and consequential: the non-geometric errors are smooth in the joint angles (gravity"
        " sag; the once-per-revolution error of an eccentric output gear). Errors that vary fast with the joint"
        " angles (gear-mesh harmonics, tens of cycles per revolution) could be learnt by no network from 144"
        " poses and would limit the one-measurement optimisation too; with them the networks' and the"
        " optimisation's results below do not hold.",
        "",
        "The calibration area (`invcal.measure.area.CalibrationArea`): 200 x 400 x 200 mm and 45° x 90° x 135° (y-x'-z''"
        " Cardan angles about the centre flange frame), 3 x 4 x 3 x 2 x 2 x 2 = 288 poses at cell centres, around"
        " the nominal pose at q = (25, -170, -10, 90, -68, 175)°, RIGHT-ABOVE-UP. The paper does not say where its"
        " area was; this centre keeps every pose 9° inside the joint limits and 54° from the wrist singularity.",
        "",
        *protocol_lines(out),
        "",
        "## Hyper-parameters, tuned apart from the reported seeds",
        "",
        *tuning_lines(out),
        "",
        "## Table 2 and section 2.1: identification",
        "",
        "| | paper | ours |",
        "|---|---|---|",
        f"| mean position error on the 120 identification poses, before | 4.3710 mm | {before_id:.4f} mm |",
        f"| after, D-H errors, paper's Q = I (mm and rad) | 0.5033 mm | {after_paper:.4f} mm "
        f"({after_paper_ori:.3f}° orientation) |",
        f"| after, D-H errors, our balanced Q (L = 500 mm/rad) | – | {after_ours:.4f} mm |",
        f"| after, D-H errors + base and tool frames (ours) | – | {after_frames:.4f} mm ({after_frames_ori:.4f}°) |",
        f"| quasi-Newton iterations | about 1000 | BFGS {int(solver.loc['bfgs_hayati_paper_q', 'iterations'])} "
        f"(paper's Q), {int(solver.loc['bfgs_hayati', 'iterations'])} (ours); IPOPT "
        f"{int(solver.loc['ipopt_hayati_paper_q', 'iterations'])} and {int(solver.loc['ipopt_hayati', 'iterations'])} |",
        f"| solve time | – | IPOPT {t2t.loc['ipopt_hayati', 'time_s']:.3f} s, BFGS {t2t.loc['bfgs_hayati', 'time_s']:.3f} s |",
        f"| linear least squares on the identification Jacobian | fails (singular) | fails: {lin['message']} |",
        "",
        "The linear method fails for the reason the paper gives: with all 24 D-H errors the identification Jacobian"
        " is singular, because joints 2 and 3 are parallel and a shift along one axis is a shift along the other"
        f" (`table2_identifiability.csv`: rank {int(t2i.loc['dh_full', 'rank'])}). Holding the redundant"
        f" Δd3 at nominal gives condition number {t2i.loc['dh_reduced', 'condition_number']:.1f};"
        f" Hayati's β on link 2 instead keeps 24 parameters at {t2i.loc['hayati_beta2', 'condition_number']:.1f}, and"
        " the same linear method then converges to IPOPT's answer. With the base and tool frames one of each"
        " redundant pair is held at nominal too, by a written convention rather than a solver's numerical choice:"
        " the D-H error that duplicates a base or tool error,"
        f" {t2i.loc['hayati_beta2+base+tool', 'held_at_nominal']} (the base's z and yaw duplicate Δd1 and Δθ1, the"
        " tool's translation and rotation the last link's a, d, α, θ), so the identified base is the frame in which"
        " the nominal first link is exact, whatever the order of the measurements.",
        "",
        "Identified against true D-H errors (`table2.csv`, D-H model, reduced set): the identified values differ"
        f" from Table 2 by up to {t2.difference.abs().max():.2f} mm and"
        f" {np.degrees(t2[t2.unit == 'rad'].difference.abs().max()):.2f}°, because the identification absorbs the"
        " non-geometric errors (sag, transmission error, base and tool misregistration) into distorted parameters:"
        " identified parameters fit the data, not the robot. This is the paper's argument against kinematic"
        f" calibration alone, and why the residual stays at {after_paper:.2f} mm (the paper's 0.50 mm).",
        "",
        "## Table 3: compensation on 100 test poses",
        "",
        "Errors on the simulated true robot at each method's joint values (never on a model):",
        "",
        table3_md,
        "",
        "Methods: " + "; ".join(f"`{k}`: {v}" for k, v in sim["methods"].items()) + ".",
        "",
        check_lines(out),
        "",
        "Differences from the paper and their causes, each from a run (`explain.csv`, `invcal/study/explain.py`):",
        "",
        *explanation_lines(out)[:3],
        f"- **optimisation** ({pos('optimisation'):.4f} mm, {ori('optimisation'):.4f}°; paper 0.0021 mm, 0.119°):"
        " one measurement at q0 anchors the model; what remains is that measurement's noise and how the error"
        " changes over the few mrad of correction. The paper evaluated on its model, we on the simulated robot."
        " The optimisation's Q does not change its solution here (six joints, a reachable target: the error is"
        " zeroed), so the paper's Q = I cannot explain its larger orientation error; we have no run that does.",
        f"- **Hopfield** and **Newton-Raphson** ({pos('hopfield'):.3f} and {pos('newton_raphson'):.3f} mm, kinematic"
        f" calibration {pos('kinematic_calibration'):.3f} mm): both take steps on the linearised error of the paper's"
        " identified model, whose accuracy bounds theirs; how they compare with it over the report seeds is in"
        " the comparisons below.",
        "",
        "The comparisons between methods are stated over the report seeds below, not from this one robot.",
        "",
        "### Off the grid",
        "",
        "The grid's three orientation dimensions have two values each, so a grid test pose shares all its"
        f" coordinate values with training poses. On {offgrid_count} test poses drawn uniformly within the grid's"
        " span instead (`table3_offgrid.csv`), a network has to interpolate:",
        "",
        "| method | grid test poses: position mean (mm) | off the grid | orientation (deg), grid | off the grid |",
        "|---|---|---|---|---|",
    ] + [
        f"| `{m}` | {pos(m):.4f} | {float(off.loc[(m, 'position_mm')]['mean']):.4f} | {ori(m):.4f} |"
        f" {float(off.loc[(m, 'orientation_deg')]['mean']):.4f} |"
        for m in off.index.get_level_values(0).unique()
    ] + [
        "",
        "### Table 3 over several robots",
        "",
        *seeds_lines(out),
        "",
        "### The per-point optimisation: IPOPT, cross-checked",
        "",
        *crosscheck_lines(out),
        "",
        "## Table 4: the experimental evaluation, simulated",
        "",
        "12 test poses spread across the area, measured once more after calibration with the Puma's specified"
        f" repeatability (±0.1 mm) and fresh noise; `later` adds a {np.linalg.norm(DRIFT_POSITION_MM):.1f} mm drift"
        " of the measuring frame, as the"
        " paper suspected; `later_no_drift` has none.",
        "",
        "| method | paper mean / SD / max (mm) | later | later, no drift |",
        "|---|---|---|---|",
    ]
    for method in t4.loc["later"].index:
        paper = PAPER_TABLE4.get(method)
        a, b = t4.loc[("later", method)], t4.loc[("later_no_drift", method)]
        lines.append(f"| `{method}` | {' / '.join(_f(v, 4) for v in paper) if paper else '–'} | "
                     f"{_f(a['mean'], 3)} / {_f(a['sd'], 3)} / {_f(a['max'], 3)} | "
                     f"{_f(b['mean'], 3)} / {_f(b['sd'], 3)} / {_f(b['max'], 3)} |")
    lines += [
        "",
        "Differences from the paper's Table 4, each from a run (`explain.csv`):",
        "",
        *explanation_lines(out)[3:],
        "",
        *drift_lines(out),
        "",
        "## Fig. 4: learning curves",
        "",
        "![Fig. 4](fig4.png)",
        "",
        "Final RMS training error (deg) per joint network: paper's LMS "
        + ", ".join(f"{v:.3f}" for v in final_lms) + "; stronger training " + ", ".join(f"{v:.4f}" for v in final_lm)
        + ". The paper reports every network below 0.1°, the transducer resolution; ours of joints "
        + (", ".join(str(j) for j in final_lms.index[final_lms > 0.1]) or "none")
        + " stay above it with LMS, "
        + (", ".join(str(j) for j in final_lm.index[final_lm > 0.1]) or "none")
        + " with the stronger training (what the LMS networks' errors cost: the `pisigma_lms` bullet under Table 3).",
        "",
        "## Fig. 5: errors per test pose",
        "",
        "![Fig. 5](fig5.png)",
        "",
        ("As in the paper, at every rank the sorted errors after the network lie between those before"
         " compensation and those after optimisation." if between else
         "Unlike the paper, the sorted errors after the network do not lie between those before compensation"
         " and after optimisation at every rank."),
        "",
        "## Fig. 6: the spiral trajectory",
        "",
        "![Fig. 6](fig6.png)",
        "",
        f"Position error along the 200-pose spiral: before {f6.before_position_mm.mean():.2f} mm (mean),"
        f" after one Hopfield iteration {f6.hopfield1_position_mm.mean():.3f} mm, after two"
        f" {f6.hopfield2_position_mm.mean():.4f} mm (the paper plots one iteration). The"
        " circuit with the paper's μ = 1e6 settles (to 1 %) in"
        f" {f6.settling_time_ms.min() * 1e3:.0f}-{f6.settling_time_ms.max() * 1e3:.0f} µs, not the paper's"
        " 'order of ms' (its J and Q units are not stated; ours are mm and rad), far inside the 25 ms cycle. Our"
        f" code takes {f6t.loc['batch_of_200', 'us_per_point']:.1f} µs per pose in a batch and"
        f" {f6t.loc['single_pose', 'us_per_point']:.0f} µs for one pose. The spiral needs joint 5 between"
        f" {np.degrees(f6.q5_rad.min()):.0f}° and {np.degrees(f6.q5_rad.max()):.0f}°,"
        f" {'beyond' if np.degrees(f6.q5_rad.abs().max()) > 100 else 'within'} the Puma's ±100°; like the paper's"
        " model study, this one ignores joint limits.",
        "",
        "## Figs. 7-9: the wrist singularity",
        "",
        "![Fig. 7](fig7.png)",
        "",
        "![Fig. 8](fig8.png)",
        "",
        "![Fig. 9](fig9.png)",
        "",
        f"Within 0.1 rad of θ5 = 0, Newton-Raphson's joint corrections reach {path_stat(near, 'newton_raphson', 'max_correction_rad'):.1f} rad"
        f" (and {float(f79[(f79.theta5_rad == 0) & (f79.method == 'newton_raphson')].max_correction_rad.iloc[0]):.0e}"
        " rad at θ5 = 0); invcal refuses those steps and reports them, and the Hopfield network's too. The paper's"
        " Hopfield network"
        " (Λ = 0) does **not** stay small here in our reproduction: its stable state is the Newton step wherever J"
        f" is invertible ({path_stat(near, 'hopfield', 'max_correction_rad'):.1f} rad), and with μ = 1e6 one 25 ms"
        f" cycle already takes it to {path_stat(near, 'hopfield_25ms', 'max_correction_rad'):.1f} rad; only its"
        " weakest mode, at the poses nearest θ5 = 0, is slower than the cycle."
        f" The stability the paper shows needs regularisation: with Λ = {f79_lambda:g} I (chosen by the tuning"
        " study on validation paths of the tuning robots) the steps it computes are at most"
        f" {path_stat(f79, 'hopfield_tuned', 'max_correction_rad'):.3f} rad and the position error at most"
        f" {path_stat(f79, 'hopfield_tuned', 'position_mm'):.3f} mm along the whole path, the steps applied as"
        f" computed; {refused('hopfield_tuned')} of its {len(f79[f79.method == 'hopfield_tuned'])} points ask"
        f" for more than invcal's {MAX_CORRECTION_RAD:g} rad limit, which refuses them (`correction_too_large`;"
        f" drawn as computed and marked ×; Λ = 0: {refused('hopfield')}). The optimisation curve is the batched"
        " Levenberg-Marquardt engine on the paper's identified model (up to 500 iterations), which"
        + (f" does not converge at {refused('optimisation')} points near θ5 = 0 (up to {opt_missed:.1f} mm there)."
           if refused("optimisation") else " converges at every point.")
        + " Far from the singularity"
        f" (|θ5| > 0.5) its mean orientation error is {ori_far['hopfield_tuned']:.2f}° against"
        f" {ori_far['before']:.2f}° before compensation and {ori_far['hopfield']:.2f}° with the paper's Λ = 0: "
        + (f"it removes {100 * (1 - ori_far['hopfield_tuned'] / ori_far['before']):.0f} % of the orientation error"
           " there" if ori_far["hopfield_tuned"] < ori_far["before"] else
           "it does not reduce the orientation error there")
        + f"; its position error there is at most {path_stat(far, 'hopfield_tuned', 'position_mm'):.2f} mm"
        f" (Hopfield, paper's settings: {path_stat(far, 'hopfield', 'position_mm'):.2f} mm).",
        "",
        "## Cost",
        "",
        "| method | paper's operations | ours, per pose in a batch of 100 (µs) | one pose, batched API (µs) |"
        " one pose, real-time path (µs) |",
        "|---|---|---|---|---|",
    ]
    paper_ops = {"pisigma": "600", "pisigma_lms": "600", "newton_raphson": "1440 (two iterations)"}
    for method in cost_b.index:
        label = f"`{method}` (batched LM)" if method == "optimisation" else f"`{method}`"
        realtime = "no real-time form" if np.isnan(cost_r[method]) else f"{cost_r[method]:.1f}"
        lines.append(f"| {label} | {paper_ops.get(method, '–')} | {cost_b[method]:.1f} | {cost_s[method]:.0f} |"
                     f" {realtime} |")
    lines += [
        f"| `optimisation_ipopt` (IPOPT per pose) | – | – | {cost_s['optimisation_ipopt']:.0f} | – |",
        "",
        f"In this timing run the cheapest method per pose in a batch is `{cost_b.idxmin()}` ({cost_b.min():.1f} µs; one"
        " run, no interval: `python benchmarks/run.py` measures ratios; the paper argues"
        f" for the pi-sigma network, here {cost_b['pisigma']:.1f} µs), and on the real-time path"
        f" `{cost_r.idxmin()}` ({cost_r.min():.1f} µs; pi-sigma {cost_r['pisigma']:.1f} µs)."
        + (" Every method fits in the 25 ms cycle on this machine, even one pose at a time."
           if max(cost_s.max(), cost_r.max()) < 25_000 else
           " Not every method fits in the 25 ms cycle one pose at a time on this machine.")
        + " Through the batched API one pose costs Python's per-call overhead"
        " (hundreds of small numpy calls); the real-time path (`invcal.compensate.realtime.RealtimeCompensator`) compiles"
        f" each method that has one ({int(cost_r.notna().sum())} of {len(cost_r)}) into one CasADi expression and"
        f" takes {cost_r.min():.0f}-{cost_r.max():.0f} µs per pose"
        f" (at most {100 * cost_r.max() / 25_000:.2f} % of the 25 ms cycle). `python benchmarks/run.py` compares"
        " the engines with other tools.",
        "",
    ]
    lines += planning_lines(out)
    lines += [
        "## Not reproduced, and why",
        "",
        "- The paper's real measurements: everything here runs on a simulated robot whose non-geometric errors we"
        " chose; Table 4's real-world drift is modelled, not observed.",
        "- The calibration area's location, the Euler convention and the pi-sigma input encoding are not given in"
        " the paper; ours are documented choices (`invcal/measure/area.py`, `invcal/compensate/pisigma.py`).",
        "- The Hopfield network's stability at the singularity with Λ = 0 (see Figs. 7-9).",
        "- The circuit's millisecond settling time (see Fig. 6).",
        "",
    ]
    path = out / "REPORT.md"
    atomic_write_text(path, "\n".join(lines))
    return path
