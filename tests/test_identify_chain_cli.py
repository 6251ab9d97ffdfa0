"""``invcal identify`` on a URDF chain with several markers, then ``invcal validate`` on held-out poses.

The simulated robot is the lift_arm fixture (a prismatic lift and 7 revolute
joints about x, y, z and tilted axes) with random placement errors and
offsets (1 mm, 0.2°), a base frame 2 m away and 4 markers on the hand,
measured with 0.05 mm noise at 40 poses (160 points, 42 free errors). The
held-out RMS must come within 25 % of the noise's expected ``sqrt(3) σ``
(the fit's own spread over 40 poses adds about ``sqrt(p / N)`` = 50 % of
that in quadrature, i.e. ~12 %).
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from invcal.cli import main
from invcal.model.chain import placement_from_xyz_rpy
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"
NOISE = 0.05
MARKERS = {"BL": [40.0, 40.0, 30.0], "BR": [40.0, -40.0, 30.0], "TL": [-40.0, 40.0, 30.0], "TR": [-40.0, -40.0, 60.0]}


def _write(path, true, q, rng, noise=NOISE):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["pose_id", "marker"] + [f"q{j + 1}_{u}" for j, u in enumerate(true.joint_units)]
                   + ["x_mm", "y_mm", "z_mm"])
        for i in range(len(q)):
            for k, name in enumerate(true.marker_names):
                p = true.marker_positions(q[i], k) + rng.normal(0, noise, 3)
                w.writerow([f"p{i}", name] + [repr(float(v)) for v in q[i]] + [repr(float(v)) for v in p])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    rng = np.random.default_rng(5)
    nominal = chain_from_urdf(URDF, tip_link="tool0")
    names = nominal.parameter_names
    err = np.where([n.endswith("_mm") for n in names], rng.normal(0, 1.0, len(names)),
                   rng.normal(0, np.radians(0.2), len(names)))
    true = nominal.with_errors(err).with_frames(placement_from_xyz_rpy([2000, -500, 300], [0.1, -0.2, 2.0]))
    true = true.with_markers(MARKERS)
    lo = np.where(np.isfinite(nominal.lower), nominal.lower, -np.pi)
    hi = np.where(np.isfinite(nominal.upper), nominal.upper, np.pi)
    folder = tmp_path_factory.mktemp("chain")
    for name, count in (("train.csv", 40), ("test.csv", 50)):
        _write(folder / name, true, rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), (count, nominal.n)), rng)
    return folder


def test_identify_then_validate_reaches_the_noise(data, capsys):
    out, val = data / "id", data / "val"
    assert main(["identify", str(URDF), str(data / "train.csv"), "--out", str(out), "--tip-link", "tool0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["status"] == "Solve_Succeeded"
    assert set(summary["by_marker"]) == set(MARKERS)
    for key in ("iterations", "seconds", "n_free", "condition_number", "position_rms_mm"):
        assert key in summary
    toml = (out / "identified.toml").read_text()
    assert 'convention = "placement"' in toml and "[markers.BL]" in toml
    capsys.readouterr()
    assert main(["validate", str(out / "identified.toml"), str(data / "test.csv"), "--out", str(val)]) == 0
    printed = capsys.readouterr().out
    assert "BL" in printed and "all" in printed
    result = json.loads((val / "summary.json").read_text())
    expected = np.sqrt(3) * NOISE
    assert abs(result["position_rms_mm"] - expected) < 0.25 * expected
    assert set(result["by_marker"]) == set(MARKERS)
    assert result["n_points"] == 200
    with open(val / "points.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 200 and {"marker", "pred_x_mm", "dx_mm", "position_error_mm"} <= set(rows[0])


def test_offsets_and_a_prior_are_options(data):
    out = data / "offsets"
    assert main(["identify", str(URDF), str(data / "train.csv"), "--out", str(out), "--tip-link", "tool0",
                 "--free", "offsets"]) == 0
    rows = list(csv.DictReader(open(out / "parameters.csv")))
    free = {(r["joint"], r["parameter"]) for r in rows if r["free"] == "true"}
    assert all(p in ("dtheta", "doffset") or j.startswith(("base", "marker")) for j, p in free)
    # offsets alone cannot absorb 1 mm / 0.2° placement errors: far above the noise
    assert json.loads((out / "summary.json").read_text())["position_rms_mm"] > 5 * NOISE
    default = json.loads((data / "id" / "summary.json").read_text()) if (data / "id").exists() else None
    out = data / "prior"
    # a prior taken as given, ten times tighter than the simulated errors: it must hold the fit back
    assert main(["identify", str(URDF), str(data / "train.csv"), "--out", str(out), "--tip-link", "tool0",
                 "--prior-mm", "0.1", "--prior-deg", "0.02"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["options"]["prior"]["scale"] == "as given"
    assert summary["position_rms_mm"] > 2 * np.sqrt(3) * NOISE
    if default is not None:
        assert default["options"]["prior"]["scale"] == "estimated"
        assert default["noise_mm"] == pytest.approx(NOISE, rel=0.3)
    report = (out / "report.md").read_text()
    assert "posterior SD" in report and "prior: Gaussian" in report


def test_bad_choices_are_refused_in_one_line(data, capsys):
    base = [str(URDF), str(data / "train.csv"), "--out", str(data / "bad"), "--tip-link", "tool0"]
    assert main(["identify", *base, "--free", "j9.dx_mm"]) == 2
    err = capsys.readouterr().err
    assert "--free j9.dx_mm" in err and len(err.strip().splitlines()) == 1
    assert main(["identify", *base, "--prior", "p.csv", "--prior-mm", "1"]) == 2
    assert main(["identify", "puma560", str(data / "train.csv"), "--out", str(data / "bad")]) == 2
    assert not (data / "bad").exists()


def test_marker_frame_is_written_and_predicts_the_same(data, capsys):
    plain, framed = data / "plain", data / "framed"
    for out, extra in ((plain, []), (framed, ["--marker-frame"])):
        assert main(["identify", str(URDF), str(data / "train.csv"), "--out", str(out), "--tip-link", "tool0",
                     *extra]) == 0
    assert "[tool]" in (framed / "identified.toml").read_text()
    rms = []
    for out in (plain, framed):
        assert main(["validate", str(out / "identified.toml"), str(data / "test.csv"), "--out", str(out / "v")]) == 0
        rms.append(json.loads((out / "v" / "summary.json").read_text())["position_rms_mm"])
    assert rms[0] == pytest.approx(rms[1], abs=1e-9)  # the frame re-expresses the markers, moves none


def test_validate_skips_a_marker_the_model_does_not_have(data, capsys):
    """A held-out session may carry a marker the identification never saw: warned about and left out."""
    out = data / "id_skip"
    assert main(["identify", str(URDF), str(data / "train.csv"), "--out", str(out), "--tip-link", "tool0"]) == 0
    text = (data / "test.csv").read_text().splitlines()
    extra = text[1].replace(",BL,", ",XX,", 1)
    (data / "extra.csv").write_text("\n".join(text + [extra]) + "\n")
    capsys.readouterr()
    assert main(["validate", str(out / "identified.toml"), str(data / "extra.csv"), "--out", str(out / "v")]) == 0
    assert "skipped 1 rows of markers" in capsys.readouterr().err
    assert json.loads((out / "v" / "summary.json").read_text())["n_points"] == 200
