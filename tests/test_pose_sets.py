"""The studies' pose sets are disjoint, and the tuning seeds are not reported seeds.

Two poses count as the same when every joint agrees to 1e-9 rad: the
drawn poses are continuous random values and grid poses differ by at least
a grid cell (tens of mrad), so any real overlap is exact and any distance
above 1e-9 rad is a different pose.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from invcal.measure.datasets import STUDY_SIZES, pose_set_rows, study_dataset
from invcal.study import pipeline
from invcal.study.tuning import TuningFileError, read_tuned

RESULTS = Path(__file__).resolve().parents[1] / "results"
SAME_RAD = 1e-9


def _shared(q):
    """Number of rows of ``q`` (P, n) that have a twin (another row within SAME_RAD in every joint)."""
    d = np.max(np.abs(q[:, None, :] - q[None, :, :]), axis=2)
    np.fill_diagonal(d, np.inf)
    return int(np.sum(d.min(axis=1) <= SAME_RAD))


def test_study_dataset_sets_are_disjoint_and_sized():
    data = study_dataset(5, pipeline.seed_config(5))
    sets = data.subsets.sets()
    assert {k: len(v) for k, v in sets.items()} == {
        "identification": STUDY_SIZES["identification"], "training": STUDY_SIZES["training"],
        "validation": 288 - STUDY_SIZES["training"] - STUDY_SIZES["test"] + STUDY_SIZES["validation_offgrid"],
        "test": STUDY_SIZES["test"] + STUDY_SIZES["test_offgrid"]}
    index = np.concatenate(list(sets.values()))
    assert np.unique(index).size == index.size == len(data.desired)  # no index in two sets
    assert _shared(data.q_nominal[index]) == 0


def test_a_shared_pose_is_detected():
    """The check can fail: a training pose copied into the test set is found."""
    data = study_dataset(5, pipeline.seed_config(5))
    q = data.q_nominal[np.concatenate([data.subsets.training, data.subsets.test[:1], data.subsets.training[:1]])]
    assert _shared(q) == 2


def test_pose_set_rows_name_every_set():
    data = study_dataset(6, pipeline.seed_config(6), sizes={"identification": 30, "validation_offgrid": 10,
                                                            "test_offgrid": 10})
    rows = pd.DataFrame(pose_set_rows(data))
    assert list(rows.columns[:3]) == ["seed", "set", "point_id"]
    assert [c for c in rows.columns if c.startswith("q")] == [f"q{j}_rad" for j in range(1, 7)]
    assert set(rows.set) == {"identification", "training", "validation", "test"}


def test_committed_pose_sets_are_disjoint():
    df = pd.read_csv(RESULTS / "pose_sets.csv")
    assert set(df.set) == {"identification", "training", "validation", "test"}
    joints = [c for c in df.columns if c.startswith("q")]
    assert df.seed.nunique() >= 11  # the paper's seed and at least 10 report seeds
    for seed, part in df.groupby("seed"):
        assert _shared(part[joints].to_numpy()) == 0, f"seed {seed}: a pose is in two sets"


def test_committed_tuning_seeds_are_not_reported():
    df = pd.read_csv(RESULTS / "tuning.csv")
    assert list(df.columns[:5]) == ["seed", "parameter", "candidate", "validation_mm", "chosen"]
    reported = set(pipeline.REPORT_SEEDS) | {pipeline.PAPER_SEED}
    assert not set(df.seed) & reported
    if (RESULTS / "table3_seeds.csv").exists():
        assert not set(pd.read_csv(RESULTS / "table3_seeds.csv").seed) & set(df.seed)
    read_tuned(RESULTS / "tuning.csv")  # one chosen candidate per parameter


def test_tuning_file_on_a_reported_seed_is_refused(tmp_path):
    df = pd.read_csv(RESULTS / "tuning.csv")
    df.loc[0, "seed"] = pipeline.REPORT_SEEDS[0]
    bad = tmp_path / "tuning.csv"
    df.to_csv(bad, index=False)
    with pytest.raises(TuningFileError, match=r"row 2, column 'seed'"):
        read_tuned(bad)


def test_missing_tuning_file_says_how_to_make_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="studies/tuning.py"):
        read_tuned(tmp_path)


def test_committed_tuning_choices_are_inside_their_grids():
    """A numeric choice at an end of its candidate grid would say the grid was too short, unless the
    criterion has flattened there: the neighbouring candidate within 1 % (a plateau)."""
    from invcal.study.tuning import parse_candidate

    df = pd.read_csv(RESULTS / "tuning.csv")
    mean = df.groupby(["parameter", "candidate"], sort=False).validation_mm.mean().reset_index()
    for parameter, part in mean.groupby("parameter", sort=False):
        values = [parse_candidate(c) for c in part.candidate]
        chosen = values[int(np.argmin(part.validation_mm.to_numpy()))]
        for key, v in chosen.items():
            if isinstance(v, (str, tuple, bool)):  # kernels, layer shapes: not on a line
                continue
            same_rest = [k for k, other in enumerate(values)
                         if all(other[x] == chosen[x] for x in chosen if x != key)]
            grid = sorted({values[k][key] for k in same_rest})
            if len(grid) < 3 or grid[0] < v < grid[-1]:
                continue
            neighbour = grid[1] if v == grid[0] else grid[-2]
            score = dict(zip([values[k][key] for k in same_rest], part.validation_mm.to_numpy()[same_rest]))
            assert score[neighbour] <= 1.01 * score[v], f"{parameter}.{key} = {v} at the end of its grid {grid}"
