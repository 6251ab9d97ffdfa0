"""The tuning study: candidates scored on validation poses of tuning seeds, the best chosen, read back."""

import numpy as np
import pandas as pd
import pytest

from invcal.study import pipeline, tuning


@pytest.fixture(scope="module")
def tuned_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("tuning")
    tuning.compute(out, quick=True, seeds=(3001,), workers=1)
    return out


def test_tuning_chooses_the_lowest_mean_validation_error(tuned_folder):
    df = pd.read_csv(tuned_folder / "tuning.csv")
    assert list(df.columns[:5]) == list(tuning.COLUMNS)
    assert set(df.parameter) == {p for stage in tuning.STAGES for p in stage}
    for parameter, part in df.groupby("parameter"):
        mean = part.groupby("candidate").validation_mm.mean()
        chosen = part[part.chosen].candidate.unique()
        assert len(chosen) == 1 and chosen[0] == mean.idxmin(), parameter
        assert np.isfinite(part.validation_mm).all() and (part.validation_mm > 0).all()


def test_read_tuned_returns_the_chosen_values(tuned_folder):
    tuned = tuning.read_tuned(tuned_folder)
    df = pd.read_csv(tuned_folder / "tuning.csv")
    for label in df[df.chosen].candidate.unique():
        for key, value in tuning.parse_candidate(label).items():
            assert getattr(tuned, key) == value


def test_candidate_labels_round_trip():
    for grid in tuning.candidates().values():
        for values in grid:
            assert tuning.parse_candidate(tuning.candidate_label(values)) == values


def test_tuning_on_a_reported_seed_is_refused(tmp_path):
    with pytest.raises(ValueError, match="reported seeds"):
        tuning.compute(tmp_path, seeds=(pipeline.REPORT_SEEDS[0],), workers=1)
    assert not (tmp_path / "tuning.csv").exists()


def test_a_second_chosen_candidate_is_refused(tuned_folder, tmp_path):
    df = pd.read_csv(tuned_folder / "tuning.csv")
    row = df.index[(df.parameter == "gp") & ~df.chosen][0]
    df.loc[row, "chosen"] = True
    df.to_csv(tmp_path / "tuning.csv", index=False)
    with pytest.raises(tuning.TuningFileError, match=rf"row {row + 2}, column 'chosen'"):
        tuning.read_tuned(tmp_path)


def test_the_hybrid_is_built_on_the_better_model_baseline(tuned_folder):
    scores = tuning.chosen_scores(tuned_folder / "tuning.csv")
    better = min(pipeline.MODEL_BASELINES, key=lambda m: scores[m][1])
    assert tuning.read_tuned(tuned_folder).hybrid_base == better
    df = pd.read_csv(tuned_folder / "tuning.csv")
    assert "hybrid_hidden=0 hybrid_ridge=0.0" in set(df[df.parameter == "hybrid"].candidate)  # no network


def test_the_criterion_weighs_position_and_orientation(tuned_folder):
    df = pd.read_csv(tuned_folder / "tuning.csv")
    L = tuning.CRITERION_MM_PER_RAD
    # the mean of sqrt(p² + (L r)²) lies between the larger of the two means and their sum (triangle inequality)
    pos, ori = df.validation_position_mm, L * np.radians(df.validation_orientation_deg)
    assert (df.validation_mm >= np.maximum(pos, ori) - 1e-12).all() and (df.validation_mm <= pos + ori + 1e-12).all()


def test_candidates_are_scored_on_validation_poses_only(monkeypatch):
    """Every error the tuning computes is on the validation poses (grid and drawn), never a test pose."""
    seen = []
    original = pipeline.Calibration.errors

    def spy(self, name, index):
        seen.append((self.data.subsets, np.asarray(index)))
        return original(self, name, index)

    monkeypatch.setattr(pipeline.Calibration, "errors", spy)
    tuning.tune_seed(3001, True, 0, pipeline.Tuned())
    assert seen
    for subsets, index in seen:
        allowed = np.concatenate([subsets.validation, subsets.validation_offgrid])
        assert np.isin(index, allowed).all()
        assert not np.isin(index, np.concatenate([subsets.test, subsets.test_offgrid, subsets.training,
                                                  subsets.identification])).any()


def test_no_network_hybrid_scores_as_its_model(tuned_folder):
    """The 0-unit hybrid is its model-based part: the same validation errors, seed by seed."""
    df = pd.read_csv(tuned_folder / "tuning.csv")
    base = tuning.read_tuned(tuned_folder).hybrid_base
    alone = df[(df.parameter == "hybrid") & (df.candidate == "hybrid_hidden=0 hybrid_ridge=0.0")].set_index("seed")
    model = df[(df.parameter == base) & df.chosen].set_index("seed")
    for col in ("validation_mm", "validation_position_mm", "validation_orientation_deg"):
        np.testing.assert_array_equal(alone[col].to_numpy(), model.loc[alone.index, col].to_numpy())


def test_the_record_names_the_hybrid_base_read_back(tuned_folder):
    import json

    record = json.loads((tuned_folder / "tuning.json").read_text())
    assert record["config"]["hybrid_base"] == tuning.read_tuned(tuned_folder).hybrid_base
