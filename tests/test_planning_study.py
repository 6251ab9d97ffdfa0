"""The planning study (``invcal/study/planning.py``) at its quick size, and its helpers' closed forms."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from invcal.study import planning, report
from invcal.study.stats import paired


def test_reach_poses_recovers_a_power_law():
    """On an exact power law the fit is exact: K* = (target / c)^(1/b) to rounding (1e-9 relative)."""
    K = np.array([10, 20, 30, 50, 100, 200])
    rms = 0.05 * K**-0.6
    target = 0.05 * 73.0**-0.6
    assert planning.reach_poses(K, rms, target) == pytest.approx(73.0, rel=1e-9)
    # K = 10 is outside the fit (below REACH_FIT_MIN_POSES): changing it changes nothing
    rms2 = rms.copy()
    rms2[0] *= 3.0
    assert planning.reach_poses(K, rms2, target) == pytest.approx(73.0, rel=1e-9)
    assert np.isnan(planning.reach_poses(K, 0.05 * K**0.1, target))  # error growing with K: no reach


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("planning")
    planning.compute(out, seed=1996, quick=True, workers=1)
    planning.plot(out)
    return Path(out)


def test_every_identification_succeeds_and_every_cell_is_there(quick):
    rows = pd.read_csv(quick / "planning.csv")
    expected = len(planning.INSTRUMENTS) * len(planning.DESIGNS) * len(planning.POSES_QUICK) * planning.SEEDS_QUICK
    assert len(rows) == expected and rows.success.all()
    assert set(rows.design) == set(planning.DESIGNS) and set(rows.robot) == set(range(planning.SEEDS_QUICK))
    assert (rows.heldout_rms_mm > 0).all() and (rows.heldout_max_mm >= rows.heldout_rms_mm).all()
    assert (quick / "planning.png").stat().st_size > 0


def test_poses_inside_the_region_and_held_out_poses_apart(quick):
    """Every design pose lies in the grid's joint box (to 1e-12 rad); no held-out pose is a design pose
    (continuous draws: the nearest is far above rounding, 1e-6 rad)."""
    poses = pd.read_csv(quick / "planning_poses.csv")
    cols = [f"q{j}_rad" for j in range(1, 7)]
    lower, upper, _ = planning.region_box()
    q = poses[cols].to_numpy()
    assert np.all(q >= lower - 1e-12) and np.all(q <= upper + 1e-12)
    held = poses[poses.instrument == "held_out"][cols].to_numpy()
    design = poses[poses.instrument != "held_out"][cols].to_numpy()
    nearest = np.min(np.max(np.abs(held[:, None, :] - design[None, :, :]), axis=2))
    assert nearest > 1e-6
    counts = poses[poses.instrument != "held_out"].fillna({"robot": -1}).groupby(
        ["instrument", "design", "poses", "robot"]).size()
    assert all(n == K for (_, _, K, _), n in counts.items())


def test_design_rows_gap_bound_and_exchange(quick):
    """The relaxation is solved (relative Kiefer-Wolfowitz gap below 1e-4, Clarabel's tolerances are 1e-10);
    the exchange never lowers the criterion; the relaxation's bound is below the planned design's
    predicted RMS (a theorem for designs drawn from the candidates; 1e-9 relative slack for rounding)."""
    d = pd.read_csv(quick / "planning_designs.csv")
    s = pd.read_csv(quick / "planning_summary.csv")
    assert (d.relaxation_status == "optimal").all() and (d.relaxation_gap_relative < 1e-4).all()
    finite = np.isfinite(d.criterion_rounded)
    assert np.isfinite(d.criterion_exchanged).all()  # every exchanged design has full rank
    assert (d.criterion_exchanged[finite] >= d.criterion_rounded[finite]).all()
    # more poses to choose from can only lower the bound; the gap against fresh poses is >= 0 (up to rounding)
    assert (d.relaxed_bound_region_rms_mm <= d.relaxed_bound_rms_mm * (1 + 1e-9)).all()
    assert (d.relaxation_gap_region >= -1e-9).all()
    for row in d.itertuples():
        pred = s[(s.instrument == row.instrument) & (s.design == "planned") & (s.poses == row.poses)]
        assert row.relaxed_bound_rms_mm <= pred.predicted_rms_mm.iloc[0] * (1 + 1e-9)
        # the predicted RMS is the exchanged criterion: noise * sqrt(-criterion)
        noise = planning.planning_model(row.instrument, 1996)[2]
        assert pred.predicted_rms_mm.iloc[0] == pytest.approx(noise * np.sqrt(-row.criterion_exchanged), rel=1e-9)


def test_random_level_and_grid_designs_are_drawn_per_robot(quick):
    """Baselines are not one lucky or unlucky draw: each robot gets its own random, level and grid poses; the
    level poses are candidates' three-level rows and the grid poses are grid poses (to 1e-12 rad)."""
    poses = pd.read_csv(quick / "planning_poses.csv")
    cols = [f"q{j}_rad" for j in range(1, 7)]
    lower, upper, grid = planning.region_box()
    for design in ("random", "levels", "grid"):
        part = poses[(poses.instrument == "cmm") & (poses.design == design) & (poses.poses == 30)]
        a, b = (part[part.robot == r][cols].to_numpy() for r in (0, 1))
        assert a.shape == b.shape == (30, 6) and not np.array_equal(a, b)
    lv = poses[(poses.design == "levels")][cols].to_numpy()
    values = np.stack([lower, 0.5 * (lower + upper), upper])
    assert np.all(np.min(np.abs(lv[None] - values[:, None, :]), axis=0) <= 1e-12)
    gp = poses[(poses.design == "grid")][cols].to_numpy()
    assert np.all(np.min(np.max(np.abs(gp[:, None, :] - grid[None]), axis=2), axis=1) <= 1e-12)


def test_report_numbers_are_computed_from_the_rows(quick):
    """The 30-pose sentence's µm figures are means of planning.csv's rows (to their 2 printed decimals), its
    bound that of planning_designs.csv, its ratio the geometric mean of the per-robot ratios, and the verdict
    follows from them."""
    lines = report.planning_lines(quick)
    rows = pd.read_csv(quick / "planning.csv")
    d = pd.read_csv(quick / "planning_designs.csv")
    s = pd.read_csv(quick / "planning_summary.csv")
    for instrument, label in (("cmm", "CMM"), ("tracker", "laser tracker")):
        line = next(x for x in lines if x.startswith(f"- **{label}"))
        m = re.search(r"30 planned poses: held-out RMS ([\d.]+) µm \(mean\) against ([\d.]+) µm for 100 random "
                      r"poses \(geometric-mean ratio ([\d.]+)", line)
        assert m, line
        mine = rows[rows.instrument == instrument]
        planned30 = mine[(mine.design == "planned") & (mine.poses == 30)].sort_values("robot").heldout_rms_mm
        random100 = mine[(mine.design == "random") & (mine.poses == 100)].sort_values("robot").heldout_rms_mm
        assert float(m.group(1)) == pytest.approx(planned30.mean() * 1e3, abs=0.006)
        assert float(m.group(2)) == pytest.approx(random100.mean() * 1e3, abs=0.006)
        ratio = np.exp(np.mean(np.log(planned30.to_numpy() / random100.to_numpy())))
        assert float(m.group(3)) == pytest.approx(ratio, abs=0.006)
        bound = d[(d.instrument == instrument) & (d.poses == 30)].iloc[0]
        assert f"a predicted RMS of {bound.relaxed_bound_rms_mm * 1e3:.2f} µm" in line
        ref = s[(s.instrument == instrument) & (s.design == "random") & (s.poses == 100)].predicted_rms_mm.iloc[0]
        # the one verdict these numbers give: met (the paired ratio's interval below 1), not met (the bound for
        # any 30 poses above the 100 random ones' prediction), else not shown
        high = paired(planned30.to_numpy(), random100.to_numpy())["ratio_high"]
        if high < 1.0:
            expected = "**met**"
        elif bound.relaxation_status == "optimal" and bound.relaxed_bound_region_rms_mm > ref:
            expected = "**not met**"
        else:
            expected = "**not shown**"
        assert expected in line, (expected, line)
        assert sum(word in line for word in ("**met**", "**not met**", "**not shown**")) == 1, line
