"""The generalisation study (``invcal.study.generalisation``), reduced: its files and units, its postures,
its determinism; and one property of the simulation and identification behind it."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from invcal.measure.chain_simulation import ChainSimulationConfig, SimulatedChain, plate_points
from invcal.study import generalisation as gen

ROOT = Path(__file__).resolve().parents[1]

SEED = 11
DETERMINISTIC = (".csv", ".md", ".png")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("generalisation")
    files = list(gen.compute(out, seed=SEED, quick=True)) + list(gen.plot(out))
    return out, files


def test_the_csv_has_its_columns_units_and_every_variant_and_group(results):
    out, files = results
    assert {p.name for p in files} == {"generalisation.csv", "generalisation_validation.csv",
                                       "generalisation_differences.csv", "generalisation_poses.csv",
                                       "generalisation_misspecified.csv",
                                       "generalisation.md", "generalisation.json", "generalisation.png"}
    df = pd.read_csv(out / "generalisation.csv")
    assert list(df.columns) == ["seed", "variant", "group", "marker", "position_rms_mm", "model_error_rms_mm",
                                "n_points", "free_parameters", "iterations", "status"]
    config = gen.GeneralisationConfig.quick()
    assert sorted(df.seed.unique()) == [SEED, SEED + 1]
    assert set(df.variant) == set(gen.VARIANTS) and set(df.group) == set(gen.GROUPS)
    assert set(df.marker) == {"m1", "m2", "m3", "m4", "all"}
    assert set(df[df.variant == "full_1marker"].marker) == {"m1"}
    fits = df[df.variant != "truth"]
    assert (fits.status == "Solve_Succeeded").all(), fits[fits.status != "Solve_Succeeded"]
    # mm, not m or µm: the truth leaves the 0.3 mm noise (0.52 mm in 3-D) plus backlash of under a few mm
    truth = df[(df.variant == "truth") & (df.marker == "all")]
    assert truth.position_rms_mm.between(0.9 * np.sqrt(3) * 0.3, 5.0).all()
    assert (truth.model_error_rms_mm == 0.0).all()
    assert (df.position_rms_mm > 0).all() and (df.model_error_rms_mm >= 0).all()
    per_pose = {"training": config.n_training, "repeated": config.n_training, "new": config.n_heldout,
                "out_of_range": config.n_heldout}
    for _, row in df.iterrows():
        markers = 1 if row.marker != "all" else 4
        assert row.n_points == per_pose[row.group] * markers
    diff = pd.read_csv(out / "generalisation_differences.csv")
    assert list(diff.columns) == ["variant", "baseline", "group", "marker", "n_seeds", "mean_difference_mm",
                                  "ci95_low_mm", "ci95_high_mm", "seeds_better"]
    assert (diff.ci95_low_mm <= diff.mean_difference_mm).all() and (diff.mean_difference_mm <= diff.ci95_high_mm).all()
    val = pd.read_csv(out / "generalisation_validation.csv")
    assert set(val.seed) == {SEED + gen.VALIDATION_OFFSET} and not set(val.seed) & set(df.seed)
    record = json.loads((out / "generalisation.json").read_text())
    assert record["seed"] == SEED and record["config"]["quick"] is True
    assert record["config"]["chosen_prior"] in [{"length_mm": m, "angle_deg": d} for m, d in config.priors]
    assert "numpy" in record["versions"]
    assert (out / "generalisation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "generalisation.md").read_text()
    assert "Recommended default" in md and "nan" not in md


def test_training_and_heldout_postures(results):
    """``repeated`` is the training postures again; ``new`` and ``out_of_range`` share none with training, the
    one inside and the other outside every joint's training range (and within its limits)."""
    out, _ = results
    poses = pd.read_csv(out / "generalisation_poses.csv")
    record = json.loads((out / "generalisation.json").read_text())["config"]
    columns = ["q1_mm"] + [f"q{j}_rad" for j in range(2, 9)]
    assert list(poses.columns) == ["seed", "group", "pose_id", *columns]
    lo, hi = np.array(record["training_lower"]), np.array(record["training_upper"])
    lower, upper = np.array(record["lower"]), np.array(record["upper"])
    for _, part in poses.groupby("seed"):
        assert part.pose_id.is_unique
        q = {g: part[part.group == g][columns].to_numpy() for g in gen.GROUPS}
        as_set = {g: {tuple(r) for r in v} for g, v in q.items()}
        assert as_set["repeated"] == as_set["training"] and len(as_set["training"]) == len(q["training"])
        assert not as_set["new"] & as_set["training"] and not as_set["out_of_range"] & as_set["training"]
        for g in ("training", "new"):
            assert ((q[g] >= lo) & (q[g] <= hi)).all()
        outside = q["out_of_range"]
        assert ((outside < lo) | (outside > hi)).all() and ((outside >= lower) & (outside <= upper)).all()


def test_same_seed_same_bytes(results, tmp_path):
    out, files = results
    again = list(gen.compute(tmp_path, seed=SEED, quick=True)) + list(gen.plot(tmp_path))
    assert sorted(p.name for p in again) == sorted(p.name for p in files)
    for path in files:
        if path.suffix in DETERMINISTIC:
            assert (tmp_path / path.name).read_bytes() == path.read_bytes(), path.name
    first, second = (json.loads((d / "generalisation.json").read_text()) for d in (out, tmp_path))
    first.pop("wall_time"), second.pop("wall_time")  # the only non-deterministic content
    assert first == second


def test_simulated_robot_draws_from_its_generator():
    nominal = gen.nominal_chain()
    a, b = (SimulatedChain(nominal, np.random.default_rng(3)) for _ in range(2))
    assert np.array_equal(a.errors, b.errors) and np.array_equal(a.base, b.base)
    assert np.array_equal(a.true.marker_points, b.true.marker_points)
    c = SimulatedChain(nominal, np.random.default_rng(4))
    assert not np.array_equal(a.errors, c.errors)
    # the markers sit on the hand plate, a few mm off their designed places; backlash only where configured
    assert np.abs(a.true.marker_points - plate_points(a.config)).max() < 10.0
    assert np.count_nonzero(a.backlash_rad) == 2
    assert np.all(np.degrees(a.backlash_rad[a.backlash_rad > 0]) >= 0.05)
    # the motion-capture frame is far from the robot
    assert np.linalg.norm(a.base[:3, 3]) >= 1500.0


def test_full_fit_recovers_the_truth_without_backlash():
    """No backlash, 37 postures x 4 markers (444 coordinates for 42 free parameters): ``full`` predicts new
    postures at the noise level.

    Expected: the prediction's own error (against the noise-free truth) is about ``sqrt(3) σ sqrt(p / N)``
    = 0.52 mm x sqrt(42 / 444) = 0.16 mm RMS (0.12-0.21 mm over seeds 11-16), so the held-out RMS against
    the measurements is about ``sqrt(1 + p / N)`` = 1.05 times the truth's own RMS on the same
    measurements (pure noise). Tolerances: 0.3 mm and 1.15, about twice the expected excess; a model that
    missed one 0.75 mm / 0.2° error would be off by about 1 mm.
    """
    config = gen.GeneralisationConfig(simulation=ChainSimulationConfig(backlash_deg=(0.0, 0.0)))
    nominal = gen.nominal_chain()
    rep = gen.simulate_replicate(SEED, config, nominal)
    assert not np.any(rep.robot.backlash_rad)
    rows, _, _ = gen.run_replicate(rep, nominal, None, variants=("full", "truth"))
    r = {(x["variant"], x["group"]): x for x in rows if x["marker"] == "all"}
    assert r["full", "new"]["status"] == "Solve_Succeeded"
    floor = np.sqrt(3) * config.simulation.noise_mm
    assert 0.9 * floor < r["truth", "new"]["position_rms_mm"] < 1.1 * floor  # the truth leaves only the noise
    assert r["full", "new"]["model_error_rms_mm"] < 0.3
    assert r["full", "new"]["position_rms_mm"] < 1.15 * r["truth", "new"]["position_rms_mm"]
    # and it fits the training data no better than the noise allows (sqrt(1 - p / N) = 0.95)
    assert r["full", "training"]["position_rms_mm"] > 0.85 * r["truth", "training"]["position_rms_mm"]


def test_identify_defaults_are_the_studys_recommendation():
    """``invcal identify``'s default prior is what the full study (committed in results/) recommends."""
    from invcal.cli.identify import DEFAULT_PRIOR_DEG, DEFAULT_PRIOR_MM

    record = json.loads((ROOT / "results" / "generalisation.json").read_text())
    rec = record["config"]["recommendation"]
    assert rec["variant"] == "full_prior_estimated"  # every error free, the prior's scale estimated
    assert (rec["prior_mm"], rec["prior_deg"]) == (DEFAULT_PRIOR_MM, DEFAULT_PRIOR_DEG)
