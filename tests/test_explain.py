"""The evidence study (``invcal.study.explain``): its CSV, its consistency with the pipeline, its words."""

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from invcal.measure.simulation import SimulationConfig
from invcal.study import explain, pipeline
from invcal.study.common import summary_rows, write_rows
from invcal.study.tuning import read_tuned

SEED = 1996
UNITS = re.compile(r".*_(mm|deg|x|x1e6|fraction|count|mrad|mm_per_deg)$")
TABLE3_METHODS = ("before", "kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "hybrid")


#: The committed tuning (the study reads its hyper-parameters from ``<out>/tuning.csv``).
TUNING = Path(__file__).resolve().parents[1] / "results" / "tuning.csv"


@pytest.fixture(scope="module")
def cal():
    return pipeline.run(SEED, True, read_tuned(TUNING))


@pytest.fixture(scope="module")
def results(tmp_path_factory, cal):
    """``explain.csv`` of a quick run and a ``table3.csv`` of the same pipeline (the methods the lines quote)."""
    out = tmp_path_factory.mktemp("explain")
    shutil.copyfile(TUNING, out / "tuning.csv")
    written = explain.compute(out, SEED, quick=True)
    assert {p.name for p in written} == {"explain.csv", "explain.json"}
    test = cal.data.subsets.test
    rows = []
    for method in TABLE3_METHODS:
        rows += summary_rows(method, *cal.errors(method, test))
    write_rows(out / "table3.csv", rows)
    return out


def frame(out):
    return pd.read_csv(out / "explain.csv")


def value(df, question, case, metric):
    row = df[(df.question == question) & (df.case == case) & (df.metric == metric)]
    assert len(row) == 1, (question, case, metric)
    return float(row.value.iloc[0])


def modified(results, tmp_path, changes):
    """A copy of the results whose ``explain.csv`` has ``changes`` ``{(question, case, metric): value}``."""
    df = frame(results)
    for (q, c, m), v in changes.items():
        hit = (df.question == q) & (df.case == c) & (df.metric == m)
        assert hit.sum() == 1, (q, c, m)
        df.loc[hit, "value"] = v
    shutil.copy(results / "table3.csv", tmp_path / "table3.csv")
    df.to_csv(tmp_path / "explain.csv", index=False)
    return tmp_path


def test_csv_has_every_question_and_units(results):
    df = frame(results)
    assert list(df.columns) == ["question", "case", "metric", "value"]
    assert set(df.question) == set(explain.QUESTIONS)
    bad = sorted(m for m in set(df.metric) if not UNITS.match(m))
    assert not bad, f"metrics without a unit: {bad}"
    for case in ("geometric_only", "all", *(f"geometric+{e}" for e in explain.EFFECTS),
                 *(f"all_but_{e}" for e in explain.EFFECTS)):
        assert value(df, "before_effects", case, "position_mean_mm") > 0
    for j in range(1, 7):
        assert value(df, "lms_joints", f"lms_joint_{j}", "position_mean_mm") >= 0


def test_all_effects_is_the_pipelines_before(results, cal):
    """Same seed, same poses, same robot: the 'all effects' case is Table 3's 'before', exactly."""
    df = frame(results)
    pos, ori = cal.errors("before", cal.data.subsets.test)
    for metric, v in (("position", pos), ("orientation", ori)):
        unit = "mm" if metric == "position" else "deg"
        assert value(df, "before_effects", "all", f"{metric}_mean_{unit}") == pytest.approx(v.mean(), rel=1e-12)
        assert value(df, "before_effects", "all", f"{metric}_sd_{unit}") == pytest.approx(v.std(ddof=1), rel=1e-12)
        assert value(df, "before_effects", "all", f"{metric}_max_{unit}") == pytest.approx(v.max(), rel=1e-12)
    # removing the cube's misalignment changes no position
    assert value(df, "before_effects", "all_but_cube", "position_mean_mm") == pytest.approx(
        value(df, "before_effects", "all", "position_mean_mm"), rel=1e-9)


def test_default_kinematic_run_is_the_pipelines_up_to_noise(results, cal):
    """Question 2 re-measures the identification poses with its own noise draws (2 µm, 5 µrad), not the pipeline's."""
    df = frame(results)
    pos, _ = cal.errors("kinematic_calibration", cal.data.subsets.test)
    assert value(df, "kinematic_residual", "default", "position_mean_mm") == pytest.approx(pos.mean(), abs=0.02)
    # all non-geometric effects removed: D-H represents the robot, only the noise is left
    assert value(df, "kinematic_residual", "all_x0", "position_mean_mm") < 0.05


def test_lms_attribution_bounds(results, cal):
    df = frame(results)
    pos, _ = cal.errors("pisigma_lms", cal.data.subsets.test)
    assert value(df, "lms_joints", "all_lms", "position_mean_mm") == pytest.approx(pos.mean(), rel=1e-9)
    # joint 6 turns about the flange's own axis: it cannot move the flange origin
    assert value(df, "lms_joints", "lms_joint_6", "lever_mm_per_deg") < 1e-3
    assert value(df, "lms_joints", "lms_joint_1", "lever_mm_per_deg") > 1.0


def test_the_drift_formula_is_the_simulated_robots(cal):
    """Question 4 moves every measured position by the drift d (a pure translation of the measuring frame);
    the simulated robot with that drift gives the same 'before' errors (noise-free; 1e-9 mm, rounding)."""
    from invcal.measure.simulation import SimulatedRobot
    from invcal.model.pose import position_error_mm
    from invcal.study import table4

    data = cal.data
    pick = explain.table4_poses(cal)
    e = cal.truth(data.q_nominal[pick])[:, :3, 3] - data.desired[pick][:, :3, 3]
    length = float(np.linalg.norm(table4.DRIFT_POSITION_MM))
    for u in np.random.default_rng(0).normal(size=(3, 3)):
        d = length * u / np.linalg.norm(u)
        robot = SimulatedRobot(data.robot.config.replace(drift_position_mm=tuple(d)), data.robot.nominal)
        simulated = position_error_mm(data.desired[pick], robot.measured_frame(data.q_nominal[pick]))
        np.testing.assert_allclose(simulated, np.linalg.norm(e + d, axis=1), rtol=0, atol=1e-9)


def test_rotation_drift_has_the_stated_mean_displacement(results):
    df = frame(results)
    low = value(df, "table4_before_drift", "random_directions", "lower_fraction")
    high = value(df, "table4_before_drift", "random_directions", "higher_fraction")
    assert 0.0 < low < 1.0 and 0.0 < high < 1.0  # both signs occur: the direction decides
    assert value(df, "table4_optimisation_sd", "rotation_drift", "displacement_mean_mm") == pytest.approx(1.0, rel=1e-3)


def test_lines_come_from_the_numbers(results, tmp_path):
    lines = explain.explanation_lines(results)
    assert len(lines) == len(explain.QUESTIONS) and all(line.startswith("- **") for line in lines)
    df = frame(results)
    # question 1: make the compliance the effect that moves the SD most, alone and removed
    g = value(df, "before_effects", "geometric_only", "position_sd_mm")
    a = value(df, "before_effects", "all", "position_sd_mm")
    out = modified(results, tmp_path, {("before_effects", "geometric+compliance", "position_sd_mm"): g + 5.0,
                                       ("before_effects", "all_but_compliance", "position_sd_mm"): a - 5.0})
    before = explain.explanation_lines(out)[0]
    assert "the compliance error changes the SD most" in before
    assert "the compliance error changes the SD most" not in lines[0]


def test_kinematic_verdict_flips(results, tmp_path):
    text = explain.explanation_lines(results)[1]
    df = frame(results)
    at = value(df, "kinematic_residual", "all_to_paper", "position_scale_for_paper_x")
    word = "more" if at > 1 else "less"
    assert f"left {word} unmodelled error" in text
    out = modified(results, tmp_path, {("kinematic_residual", "all_to_paper", "position_scale_for_paper_x"):
                                       0.5 if at > 1 else 2.0})
    flipped = explain.explanation_lines(out)[1]
    assert f"left {'less' if word == 'more' else 'more'} unmodelled error" in flipped


def test_lms_and_table4_words_flip(results, tmp_path):
    df = frame(results)
    no_drift = value(df, "table4_before_drift", "no_drift", "position_mean_mm")
    out = modified(results, tmp_path, {
        ("lms_joints", "lms_joint_5", "position_rms_mm"): 100.0,  # joint 5's network now dominates
        ("table4_before_drift", "table4_direction", "position_mean_mm"): no_drift - 0.5,
        ("table4_before_drift", "random_directions", "at_or_below_paper_ratio_fraction"): 0.0,
        ("table4_optimisation_sd", "repeatability_only", "position_sd_median_mm"): 0.1416,
    })
    lms, before4, sd4 = explain.explanation_lines(out)[2:5]
    assert "joint 5 makes most of it" in lms
    assert "drift lowers it to" in before4
    assert "points against the errors" in before4 and "hardly consistent" in before4
    assert "Of the three, the specified repeatability alone gives the spread nearest" in sd4


def test_check_lines(results, tmp_path):
    line = explain.check_lines(results)
    assert line.startswith("Checks against the paper") and "`pisigma_lms`" in line
    assert "hybrid" not in line  # methods are compared over the report seeds, not on one robot
    t3 = pd.read_csv(results / "table3.csv")
    t3.loc[(t3.method == "pisigma_lms") & (t3.metric == "position_mm"), "mean"] = 0.65
    t3.to_csv(tmp_path / "table3.csv", index=False)
    changed = explain.check_lines(tmp_path)
    assert "0.647 mm: yes (0.650 mm, +0%, worse)" in changed


def test_with_effects_and_crossing():
    c = SimulationConfig()
    none = explain.with_effects(c, explain.EFFECTS, 0.0)
    assert not np.isfinite(none.joint_stiffness_Nm_per_rad).any()
    assert not np.any(none.transmission_amplitude_rad) and not np.any(none.base_position_mm)
    assert none.cmm_position_sigma_mm == c.cmm_position_sigma_mm  # the noise stays
    twice = explain.with_effects(c, ("compliance",), 2.0)
    assert twice.joint_stiffness_Nm_per_rad[1] == c.joint_stiffness_Nm_per_rad[1] / 2
    assert explain.crossing([0, 1, 2], [0.0, 0.5, 1.5], 1.0) == (1.5, 1.0, 2.0)
    assert np.isnan(explain.crossing([0, 1, 2], [0.0, 0.5, 0.6], 1.0)[0])
