"""``invcal plan``: the poses it writes, its record, and its refusals."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import mutate, refused

from invcal.cli import main
from invcal.model.puma560 import puma560


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "poses.csv"
    assert main(["plan", "puma560", "--poses", "30", "--candidates", "400", "--criterion", "I", "--seed", "3",
                 "--out", str(out)]) == 0
    return out


def test_plan_writes_the_poses_and_its_record(planned):
    df = pd.read_csv(planned)
    assert list(df.columns) == [f"q{j}_rad" for j in range(1, 7)] and len(df) == 30
    robot = puma560()
    q = df.to_numpy()
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    assert len(np.unique(q, axis=0)) == 30  # distinct poses
    record = json.loads(planned.with_suffix(".json").read_text())
    design = record["design"]
    assert design["status"] in ("converged", "max_sweeps") and design["value"] >= design["value_rounded"]
    assert record["config"]["candidates_kept"] == 400 and len(record["config"]["free"]) > 20
    plan, rand = record["predicted"]["plan"], record["predicted"]["random"]
    # the I-criterion minimises the mean predicted position variance over the candidates: the plan's
    # predicted accuracy is better than K random candidates' (by far, not by rounding)
    assert plan["position_sd_mean_mm"] < 0.9 * rand["position_sd_mean_mm"]
    assert set(plan["parameter_sd"]) == set(record["config"]["free"])


def test_planned_poses_feed_simulate(planned, tmp_path):
    out = tmp_path / "m.csv"
    assert main(["simulate", "--joints", str(planned), "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 30


def test_plan_refuses_bad_input(tmp_path, capsys, planned):
    out = tmp_path / "p.csv"
    refused(capsys, main(["plan", "puma560", "--poses", "5", "--candidates", "200", "--out", str(out)]),
            "--poses 5", "free parameters")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--around", "0,1", "--out", str(out)]),
            "--around", "6 joints")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--out", str(planned)]), str(planned))
    bad = tmp_path / "cand.csv"
    bad.write_text(mutate(planned.read_text(), 2, "q3_rad", "x"))
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--candidates-file", str(bad), "--out", str(out)]),
            str(bad), "q3_rad")
    assert not out.exists() and not out.with_suffix(".json").exists()
