"""Every study, reduced (``quick``), through ``invcal reproduce``; and their determinism."""

import json
from pathlib import Path

import pandas as pd
import pytest

from invcal.cli import main
from invcal.study import pipeline
from invcal.study.reproduce import STUDIES

SEED = 5
#: The committed tuning: the studies read their hyper-parameters from it.
TUNING = str(Path(__file__).resolve().parents[1] / "results" / "tuning.csv")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    assert main(["reproduce", "--out", str(out), "--seed", str(SEED), "--quick", "--tuning", TUNING]) == 0
    return out


def test_every_study_writes_its_files(results):
    record = json.loads((results / "reproduce.json").read_text())
    assert record["seed"] == SEED and record["config"] == {"quick": True}
    for name, _ in STUDIES:
        study = json.loads((results / f"{name}.json").read_text())
        # the seeds study records its report seeds, every other the paper table's seed
        assert (study["seed"] == list(pipeline.REPORT_SEEDS[:2]) if name == "table3_seeds"
                else study["seed"] == SEED) and "numpy" in study["versions"]
    for png in ("fig4", "fig5", "fig6", "fig7", "fig8", "fig9"):
        assert (results / f"{png}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (results / "REPORT.md").read_text()
    for heading in ("## Table 2", "## Table 3", "## Table 4", "## Fig. 4", "## Fig. 5", "## Fig. 6",
                    "## Figs. 7-9", "## Cost", "## Not reproduced"):
        assert heading in report


def test_table3_has_every_method_and_metric(results):
    t3 = pd.read_csv(results / "table3.csv")
    assert list(t3.columns) == ["method", "metric", "mean", "sd", "max"]
    methods = {"before", "kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "hopfield",
               "newton_raphson", "hybrid", "polynomial"}
    assert methods <= set(t3.method)
    assert set(t3.metric) == {"position_mm", "orientation_deg"}
    assert (t3["max"] >= t3["mean"]).all() and (t3["sd"] >= 0).all()
    pos = t3[t3.metric == "position_mm"].set_index("method")["mean"]
    # even reduced, the ordering the paper reports holds
    assert pos["optimisation"] < pos["kinematic_calibration"] < pos["before"]
    points = pd.read_csv(results / "table3_points.csv")
    assert len(points) == 100 * t3.method.nunique()


def test_other_tables_and_figure_data(results):
    t4 = pd.read_csv(results / "table4.csv")
    assert set(t4.scenario) == {"later", "later_no_drift"} and (t4.groupby("scenario").size() == 6).all()
    f79 = pd.read_csv(results / "fig7_9.csv")
    zero = f79[(f79.theta5_rad == 0.0) & (f79.method == "newton_raphson")]
    assert zero.status.iloc[0] == "near_singular"
    f6 = pd.read_csv(results / "fig6_trajectory.csv")
    assert len(f6) == 200 and (f6.hopfield1_position_mm < f6.before_position_mm).all()
    ident = pd.read_csv(results / "table2_identifiability.csv").set_index("parameterisation")
    assert ident.loc["dh_full", "rank"] == 23 and ident.loc["hayati_beta2", "rank"] == 24


def test_same_seed_same_bytes(results, tmp_path):
    """A second run, from scratch, reproduces every deterministic file byte for byte."""
    pipeline.run.cache_clear()
    import io

    from invcal.study.reproduce import reproduce

    reproduce(tmp_path, SEED, quick=True, stream=io.StringIO(), tuning=TUNING)
    timed = {"table2_timing.csv", "fig6_timing.csv", "fig6.png", "cost.csv", "REPORT.md"}  # wall times
    compared = 0
    for path in results.iterdir():
        if path.suffix in (".csv", ".png") and path.name not in timed:
            assert (tmp_path / path.name).read_bytes() == path.read_bytes(), path.name
            compared += 1
    assert compared >= 15


def test_table3_over_seeds_and_the_ipopt_cross_check(results):
    """The seeds study (2 report seeds when reduced): long form, every method, paired differences, and
    IPOPT agreeing with the batched LM on every training target of the paper table's seed and the report
    seeds. IPOPT's result counts only within 1e-6 mm / 1e-9 rad of the target and LM's within 1e-9 mm, so
    the two flange positions may differ by up to ~1e-6 mm: the bound is 2e-6 mm. The minimiser is unique
    (six joints, full rank) and no joint's lever arm on the flange point or orientation is below ~100 mm
    (wrist joints act on orientation with 1 rad/rad), so the joints agree to 2e-6 mm / 100 mm = 2e-8 rad."""
    df = pd.read_csv(results / "table3_seeds.csv")
    assert list(df.columns) == ["seed", "method", "metric", "value"]
    assert sorted(df.seed.unique()) == list(pipeline.REPORT_SEEDS[:2])
    assert set(df.method) == set(pipeline.METHODS)
    assert {"grid_position_mean_mm", "offgrid_position_mean_mm", "grid_orientation_mean_deg"} <= set(df.metric)
    diffs = pd.read_csv(results / "table3_seeds_differences.csv")
    for col in ("a", "b", "metric", "n", "difference", "difference_low", "difference_high", "ratio", "wins"):
        assert col in diffs.columns
    check = pd.read_csv(results / "table3_crosscheck.csv")
    assert (check.ipopt_status == "converged").all()
    assert (check.lm_status == "converged").all() and set(check.seed) == {SEED, *pipeline.REPORT_SEEDS[:2]}
    assert check.dq_max_rad.max() < 2e-8 and check.position_difference_mm.max() < 2e-6
    sets = pd.read_csv(results / "pose_sets.csv")
    assert set(sets.seed) == {SEED, *pipeline.REPORT_SEEDS[:2], pipeline.TUNING_SEEDS[0]}
    report = (results / "REPORT.md").read_text()
    assert "### Table 3 over several robots" in report and "crosscheck.png" in report


def test_every_study_records_the_tuned_values_it_read(results):
    """The hyper-parameters the studies used are the ones chosen in tuning.csv, not defaults."""
    from invcal.study.tuning import read_tuned

    tuned = read_tuned(TUNING).to_dict()
    assert json.loads((results / "table3.json").read_text())["config"]["tuned"] == tuned
    assert json.loads((results / "table3_seeds.json").read_text())["config"]["tuned"] == tuned
    assert json.loads((results / "fig7_9.json").read_text())["config"]["tuned_lambda"] == tuned["hopfield_lambda"]
    assert (results / "tuning.csv").read_bytes() == Path(TUNING).read_bytes()
    assert "tuning.csv" in json.loads((results / "reproduce.json").read_text())["files"]


def test_the_optimisation_uses_the_tuned_identification_weight(results):
    from invcal.study.tuning import read_tuned

    tuned = read_tuned(TUNING)
    cal = pipeline.run(SEED, True, tuned)
    assert cal.compensators["optimisation"].weights.balance_mm_per_rad == tuned.optimisation_L
    assert cal.fast_optimisation.weights.balance_mm_per_rad == tuned.optimisation_L
