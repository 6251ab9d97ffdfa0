"""Your own robot, end to end: identify, fit, compensate, evaluate, export URDF; and every rejection."""

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
from conftest import write_targets

from invcal import DHRobot, puma560
from invcal.cli import build_parser, main
from invcal.evaluate.iso9283 import iso9283
from invcal.measure.measurements import Measurements, write_measurements


def three_parallel_axes():
    return DHRobot(
        a=[0.0, 400.0, 350.0, 0.0, 0.0, 0.0], d=[300.0, 0.0, 0.0, 120.0, 100.0, 80.0],
        alpha=[np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0],
        lower=[-3.0] * 6, upper=[3.0] * 6, name="parallel3",
    )


def test_second_robot_whole_chain_to_1e_3_mm(tmp_path):
    """A 6-joint arm with axes 2, 3 and 4 parallel: robot file and measurements in, corrected joints out."""
    nominal = three_parallel_axes()
    truth = nominal.with_errors(np.random.default_rng(3).normal(scale=[0.5, 0.5, 2e-3, 2e-3], size=(6, 4)))
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, (80, 6))
    nominal.save(tmp_path / "robot.toml")
    write_measurements(tmp_path / "m.csv", Measurements(q, truth.fk(q), tuple(f"m{k}" for k in range(80))))
    assert main(["identify", str(tmp_path / "robot.toml"), str(tmp_path / "m.csv"), "--out", str(tmp_path / "id"),
                 "--no-frames"]) == 0
    # targets: desired poses and the controller's nominal joint values for them (no closed-form IK here),
    # away from this arm's singular configurations (there the solver reports "max_iterations" instead)
    q0 = rng.uniform(-2.0, 2.0, (200, 6))
    s = np.linalg.svd(nominal.jacobian(q0) * np.array([1, 1, 1, 500, 500, 500.0])[:, None], compute_uv=False)
    q0 = q0[s[:, 0] / s[:, -1] < 100][:30]
    T = nominal.fk(q0)
    write_targets(tmp_path / "targets.csv", T, q0)
    out = tmp_path / "corrected.csv"
    assert main(["compensate", "--robot", str(tmp_path / "robot.toml"), "--identified",
                 str(tmp_path / "id" / "identified.toml"), "--method", "optimisation", "--targets",
                 str(tmp_path / "targets.csv"), "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert (df.status == "converged").all()
    q = df[[f"q{j}_rad" for j in range(1, 7)]].to_numpy()
    np.testing.assert_array_equal(df[[f"q{j}_nominal_rad" for j in range(1, 7)]].to_numpy(), q0)
    np.testing.assert_allclose(df[[f"dq{j}_rad" for j in range(1, 7)]].to_numpy(), q - q0, atol=1e-15)
    reached = truth.fk(q)  # on the true robot
    assert np.linalg.norm(reached[:, :3, 3] - T[:, :3, 3], axis=1).max() < 1e-3
    assert df.predicted_position_mm.max() < 1e-6


@pytest.fixture(scope="module")
def puma_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("puma")
    assert main(["simulate", "--out", str(d / "m.csv"), "--seed", "4"]) == 0
    assert main(["identify", "puma560", str(d / "m.csv"), "--out", str(d / "id")]) == 0
    m = pd.read_csv(d / "m.csv")
    sel = m.iloc[::12]
    q0 = sel[[f"q{j}_rad" for j in range(1, 7)]].to_numpy()
    write_targets(d / "targets.csv", puma560().fk(q0), ids=list(sel.point_id))
    return d


@pytest.mark.parametrize("method", ["newton", "optimisation", "hopfield", "kinematic", "pisigma", "hybrid"])
def test_puma_every_method(puma_run, method, tmp_path):
    d = puma_run
    ident = str(d / "id" / "identified.toml")
    extra = []
    if method in ("pisigma", "hybrid"):
        comp = tmp_path / f"{method}.json"
        assert main(["fit", method, "--robot", "puma560", "--identified", ident, "--measurements",
                     str(d / "m.csv"), "--out", str(comp), "--epochs", "30"]) == 0
        extra = ["--compensator", str(comp)]
    out = tmp_path / "corrected.csv"
    # no joint columns in the targets: the Puma's nominal IK gives them
    assert main(["compensate", "--robot", "puma560", "--identified", ident, "--method", method, "--targets",
                 str(d / "targets.csv"), "--out", str(out), "--frame", "instrument"] + extra) == 0
    df = pd.read_csv(out)
    assert len(df) == 24 and df.status.isin(["ok", "converged"]).all()
    after = tmp_path / "after.csv"
    assert main(["simulate", "--out", str(after), "--joints", str(out), "--repeat", "3", "--seed", "5"]) == 0
    ev = tmp_path / "eval"
    assert main(["evaluate", "--robot", "puma560", "--identified", ident, "--targets", str(d / "targets.csv"),
                 "--measurements", str(after), "--out", str(ev), "--frame", "instrument"]) == 0
    errors = pd.read_csv(ev / "evaluation.csv")
    iso = pd.read_csv(ev / "iso9283.csv")
    assert len(errors) == 72 and len(iso) == 24 and (iso.measurements == 3).all()
    # every method removes most of the 4-5 mm error on the simulated robot
    assert errors.position_error_mm.mean() < 0.6


def test_iso9283_closed_form():
    Tc = np.eye(4)
    Tc[:3, 3] = [100.0, 0.0, 0.0]
    att = np.tile(np.eye(4), (4, 1, 1))
    att[:, :3, 3] = [[101, 0, 0], [101, 0, 2], [101, 2, 0], [101, 2, 2]]  # barycentre (101, 1, 1)
    s = iso9283(Tc, att)
    assert s["AP_mm"] == pytest.approx(np.sqrt(3.0))
    # every attained point is sqrt(2) from the barycentre: mean sqrt(2), SD 0
    assert s["RP_mm"] == pytest.approx(np.sqrt(2.0))
    assert s["AP_deg"] == pytest.approx(0.0, abs=1e-12)


def test_export_urdf_matches_the_identified_model(puma_run, tmp_path):
    ident = puma_run / "id" / "identified.toml"
    robot = DHRobot.load(ident)
    assert robot.has_frames and robot.hayati.any()
    out = tmp_path / "calibrated.urdf"
    assert main(["export-urdf", str(ident), str(out)]) == 0
    model = pin.buildModelFromUrdf(str(out))
    data = model.createData()
    tool = model.getFrameId("tool")
    for q in np.random.default_rng(6).uniform(-2.0, 2.0, (10, 6)):
        pin.framesForwardKinematics(model, data, q)
        T = data.oMf[tool].homogeneous.copy()
        T[:3, 3] *= 1000.0  # URDF is in metres
        # both are exact chains of the same rigid transforms: rounding of ~1 m numbers
        assert np.abs(T - robot.fk(q)).max() < 1e-9


def one_line_error(capsys, *fragments):
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    for f in fragments:
        assert f in err, err


def test_rejections(puma_run, tmp_path, capsys):
    d = puma_run
    ident = str(d / "id" / "identified.toml")
    out = tmp_path / "out.csv"
    bad_m = tmp_path / "bad_m.csv"
    bad_m.write_text(open(d / "m.csv").read().replace("qz", "q_z", 1))
    cases = [
        (["fit", "pisigma", "--robot", "puma560", "--identified", ident, "--measurements", str(bad_m), "--out",
          str(out)], (str(bad_m), "column qz", "missing column")),
        (["fit", "hybrid", "--robot", "puma560", "--identified", str(tmp_path / "none.toml"), "--measurements",
          str(d / "m.csv"), "--out", str(out)], ("none.toml", "cannot read")),
        (["compensate", "--robot", "puma560", "--identified", ident, "--method", "pisigma", "--targets",
          str(d / "targets.csv"), "--out", str(out)], ("--compensator",)),
        (["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--targets",
          str(bad_m), "--out", str(out), "--frame", "instrument"], (str(bad_m), "column qz")),
        (["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--targets",
          str(d / "targets.csv"), "--out", str(out), "--config", "UP-UP", "--frame", "base"], ("--config",)),
        (["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--targets",
          str(d / "targets.csv"), "--out", str(out)], ("identified [base]", "--frame instrument", "--frame base")),
        (["evaluate", "--robot", "puma560", "--identified", ident, "--targets", str(d / "targets.csv"),
          "--measurements", str(d / "m.csv"), "--frame", "base"], ("m.csv", "column point_id", "is not a point_id")),
        (["evaluate", "--robot", "puma560", "--identified", ident, "--targets", str(d / "targets.csv"),
          "--measurements", str(d / "m.csv")], ("identified [base]", "--frame instrument")),
        (["evaluate", "--robot", "puma560", "--targets", str(d / "targets.csv"), "--measurements", str(d / "m.csv"),
          "--frame", "base"], ("--frame base", "--identified")),
        (["export-urdf", str(bad_m), str(tmp_path / "x.urdf")], (str(bad_m), "not valid TOML")),
        (["simulate", "--out", str(out), "--joints", str(bad_m), "--repeat", "0"], ("--repeat",)),
    ]
    for argv, fragments in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys, *fragments)
        assert not out.exists() and not (tmp_path / "x.urdf").exists()
    # a compensator fitted with another identified model is refused
    comp = tmp_path / "p.json"
    assert main(["fit", "pisigma", "--robot", "puma560", "--identified", ident, "--measurements", str(d / "m.csv"),
                 "--out", str(comp), "--epochs", "5"]) == 0
    capsys.readouterr()
    other = tmp_path / "other.toml"
    other.write_text(open(ident).read().replace("puma560_identified", "other"))
    assert main(["compensate", "--robot", "puma560", "--identified", str(other), "--method", "pisigma",
                 "--compensator", str(comp), "--targets", str(d / "targets.csv"), "--out", str(out),
                 "--frame", "base"]) == 2
    one_line_error(capsys, "p.json", "identified_sha256", "another identified model")
    comp.write_text("{not json")
    assert main(["compensate", "--robot", "puma560", "--identified", ident, "--method", "pisigma",
                 "--compensator", str(comp), "--targets", str(d / "targets.csv"), "--out", str(out),
                 "--frame", "base"]) == 2
    one_line_error(capsys, "p.json", "invalid JSON")
    # targets without joint values, for a robot with no built-in inverse kinematics
    three_parallel_axes().save(tmp_path / "r.toml")
    T = three_parallel_axes().fk(np.zeros((2, 6)) + 0.3)
    write_targets(tmp_path / "t.csv", T)
    robot_ident = tmp_path / "r.toml"
    assert main(["compensate", "--robot", str(robot_ident), "--identified", str(robot_ident), "--method", "kinematic",
                 "--targets", str(tmp_path / "t.csv"), "--out", str(out)]) == 2
    one_line_error(capsys, "t.csv", "column q1_rad", "Puma 560 only")
    assert not out.exists()


def test_every_command_help_shows_an_example():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        text = p.format_help()
        if name == "robot":
            inner = next(a for a in p._actions if a.dest == "robot_command")
            text = "".join(q.format_help() for q in inner.choices.values())
        assert "example" in text, name
