"""The command line on a serial chain: ``robot show`` / ``export-urdf`` of a URDF or a placement-form file,
``fit``, ``compensate`` and ``evaluate`` with a chain robot (``qK_mm`` for its prismatic lift), and the one-line
refusals (exit 2, nothing written) of what a chain cannot do: ``simulate`` (the Puma 560 study simulator),
``compensate --config`` (the Puma's closed-form inverse kinematics), targets without joint values, an identified
model with other joint kinds, marker measurements for ``evaluate``.

The robot is ``tests/data/lift_arm.urdf`` (``--tip-link tool0``: a prismatic lift and seven revolute joints);
the identified model is it with errors of ~0.2 mm / 1 mrad per parameter, saved as a placement-form robot file;
targets are nominal poses at joint values in a local work area (as in ``tests/test_chain_compensators.py``).

Tolerances: a compensated row is judged by the identified model's pose at the written joint values — the
model-based methods (kinematic, optimisation: LM to 1e-9 mm; Newton-Raphson and Hopfield: 4 iterations with the
nominal Jacobian, ~1e-8 mm) to 1e-6 mm, the CSV's full-precision floats adding nothing; ``evaluate`` of
"measurements" that are the identified model's poses at those joints must report the same, to 1e-6 mm.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import refused

from invcal.cli import main
from invcal.errors import EXIT_OK, EXIT_PARTIAL
from invcal.measure.measurements import (
    Measurements,
    read_joint_table,
    write_measurements,
)
from invcal.model.chain import SerialChain
from invcal.model.pose import position_error_mm
from invcal.model.robotfile import load_robot
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"
LINKS = ["--tip-link", "tool0"]


def work_area(chain, count, seed=7):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    return lo + 0.45 * (hi - lo) + rng.uniform(-1.0, 1.0, (count, chain.n)) * np.where(chain.prismatic, 40.0, 0.15)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("chain_cli")
    nominal = chain_from_urdf(URDF, tip_link="tool0")
    rng = np.random.default_rng(5)
    length = nominal.error_is_length()
    identified = nominal.with_errors(np.where(length, rng.normal(0, 0.2, length.size),
                                              rng.normal(0, 1e-3, length.size)))
    identified.renamed("lift_arm_identified").save(d / "identified.toml")
    identified = load_robot(d / "identified.toml")
    units = nominal.joint_units
    q = work_area(nominal, 360)
    ids = tuple(f"p{k}" for k in range(360))
    # measurements for fit: the identified model as the real robot, full poses at the commanded joints
    write_measurements(d / "m.csv", Measurements(q[:300], identified.fk(q[:300]), ids[:300], "sim", True,
                                                 joint_units=units))
    # targets: nominal poses (what the controller's IK of them gives: q) with their joint values
    write_measurements(d / "targets.csv", Measurements(q[300:], nominal.fk(q[300:]), ids[300:], "targets", True,
                                                       joint_units=units))
    write_measurements(d / "targets_rad.csv", Measurements(q[300:], nominal.fk(q[300:]), ids[300:], "t", True,
                                                           joint_units=("rad",) * 8))
    pd.read_csv(d / "targets.csv").drop(columns=[f"q{j}_{u}" for j, u in enumerate(units, start=1)]).to_csv(
        d / "targets_no_q.csv", index=False)
    return {"dir": d, "nominal": nominal, "identified": identified, "q": q[300:], "T": nominal.fk(q[300:])}


def compensate_args(files, method, out, *extra):
    d = files["dir"]
    return ["compensate", "--robot", str(URDF), *LINKS, "--identified", str(d / "identified.toml"), "--method",
            method, "--frame", "instrument", "--targets", str(d / "targets.csv"), "--out", str(out), *extra]


# ------------------------------------------------------------------------------------------------ robot show


def test_robot_show_prints_the_chain(capsys):
    assert main(["robot", "show", str(URDF), *LINKS]) == EXIT_OK
    out = capsys.readouterr().out
    assert "lift_arm: serial chain of 8 joints (7 revolute, 1 prismatic)" in out
    assert "flange (tip link): tool0" in out
    lines = {line.split()[1]: line for line in out.splitlines() if line.split()[:1] and line.split()[0].isdigit()}
    assert list(lines) == ["lift", "j1", "j2", "j3", "j4", "j5", "j6", "j7"]
    assert "prismatic" in lines["lift"] and "-200.000 mm" in lines["lift"] and "350.000 mm" in lines["lift"]
    assert "[0.48 -0.6 0.64]" in lines["j5"] and "-114.59 deg" in lines["j5"]
    assert lines["j4"].split()[-2:] == ["-", "-"]  # continuous: no limits
    # the placement of j2 (fixed joints folded in): xyz 0 0 110 mm, rpy 0.2 0.1 -0.05 rad in degrees
    assert "110.0000" in lines["j2"] and "11.4592" in lines["j2"]


def test_robot_show_prints_base_tool_and_markers_of_a_placement_file(files, tmp_path, capsys):
    from invcal.model.chain import placement_from_xyz_rpy

    chain = files["nominal"].with_frames(base=placement_from_xyz_rpy([1.0, 2.0, 3.0], [0.0, 0.0, 0.5]))
    chain = chain.with_markers({"m1": [10.0, 0.0, 5.0]})
    chain.save(tmp_path / "c.toml")
    assert main(["robot", "show", str(tmp_path / "c.toml")]) == EXIT_OK
    out = capsys.readouterr().out
    assert "base: xyz_mm [1.0000, 2.0000, 3.0000], rpy_deg [0.0000, 0.0000, 28.6479]" in out
    assert "marker m1: [10.0000, 0.0000, 5.0000] mm" in out


def test_robot_show_still_prints_the_dh_table(capsys):
    assert main(["robot", "show", "puma560"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "standard Denavit-Hartenberg" in out and "alpha_deg" in out


def test_robot_show_of_a_tree_needs_the_tip_link(capsys):
    refused(capsys, main(["robot", "show", str(URDF)]), "--tip-link is required", "tool0")
    refused(capsys, main(["robot", "show", "puma560", "--tip-link", "tool0"]), "built-in robot")


# ----------------------------------------------------------------------------------------------- export-urdf


@pytest.mark.parametrize("source", ["urdf", "toml"])
def test_export_urdf_of_a_chain(files, tmp_path, capsys, source):
    args = [str(URDF), *LINKS] if source == "urdf" else [str(files["dir"] / "identified.toml")]
    chain = files["nominal"] if source == "urdf" else files["identified"]
    assert main(["export-urdf", args[0], str(tmp_path / "out.urdf"), *args[1:]]) == EXIT_OK
    assert "7 revolute and 1 prismatic joints, metres" in capsys.readouterr().out
    back = chain_from_urdf(tmp_path / "out.urdf", base_link="world", tip_link="tool")
    assert np.abs(back.fk(files["q"]) - chain.fk(files["q"])).max() < 1e-9


# -------------------------------------------------------------------------------------------------- simulate


def test_simulate_refuses_a_chain_robot(tmp_path, capsys):
    out = tmp_path / "m.csv"
    refused(capsys, main(["simulate", "--out", str(out), "--robot", str(URDF), *LINKS]),
            "serial chain of 8 joints", "simulates the Puma 560")
    refused(capsys, main(["simulate", "--out", str(out), "--robot", "puma560_actual"]), "other than the Puma 560")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_simulate_accepts_the_puma_by_name(tmp_path):
    assert main(["simulate", "--out", str(tmp_path / "m.csv"), "--robot", "puma560", "--points", "random:5"]) == 0


# ------------------------------------------------------------------------------------------------ compensate


@pytest.mark.parametrize("method", ["kinematic", "optimisation", "newton", "hopfield"])
def test_compensate_a_chain(files, tmp_path, capsys, method):
    out = tmp_path / "c.csv"
    extra = ["--iterations", "4"] if method in ("newton", "hopfield") else []
    assert main(compensate_args(files, method, out, *extra)) == EXIT_OK, capsys.readouterr().err
    table = pd.read_csv(out)
    assert {"q1_mm", "q1_nominal_mm", "dq1_mm", "q2_rad", "dq8_rad"} <= set(table.columns)
    assert not {"q1_rad", "dq1_rad", "q1_nominal_rad"} & set(table.columns)
    assert set(table["status"]) <= {"ok", "converged"}
    q, _ = read_joint_table(out, files["nominal"])  # the written corrected joints, q1_mm first
    assert position_error_mm(files["T"], files["identified"].fk(q)).max() < 1e-6
    assert table["predicted_position_mm"].max() < 1e-6
    np.testing.assert_allclose(table["q1_nominal_mm"], files["q"][:, 0])


@pytest.mark.parametrize("method", ["pisigma", "hybrid"])
def test_fit_and_compensate_a_chain(files, tmp_path, capsys, method):
    d = files["dir"]
    net = tmp_path / "net.json"
    assert main(["fit", method, "--robot", str(URDF), *LINKS, "--identified", str(d / "identified.toml"),
                 "--measurements", str(d / "m.csv"), "--out", str(net), "--epochs", "60"]) == EXIT_OK
    out = tmp_path / "c.csv"
    code = main(compensate_args(files, method, out, "--compensator", str(net)))
    assert code in (EXIT_OK, EXIT_PARTIAL), capsys.readouterr().err
    table = pd.read_csv(out)
    ok = table["status"].isin(["ok", "converged"]).to_numpy()
    assert ok.mean() > 0.9
    q, _ = read_joint_table(out, files["nominal"])
    before = position_error_mm(files["T"], files["identified"].fk(files["q"]))
    after = position_error_mm(files["T"], files["identified"].fk(q))
    assert after[ok].mean() < 0.5 * before[ok].mean()


def test_compensate_refuses_config_for_a_chain(files, tmp_path, capsys):
    out = tmp_path / "c.csv"
    refused(capsys, main(compensate_args(files, "kinematic", out, "--config", "RIGHT-ABOVE-UP")),
            "--config", "serial chain of 8 joints")
    assert not out.exists()


def test_compensate_a_chain_needs_the_joint_values(files, tmp_path, capsys):
    args = compensate_args(files, "kinematic", tmp_path / "c.csv")
    args[args.index("--targets") + 1] = str(files["dir"] / "targets_no_q.csv")
    refused(capsys, main(args), "q1_mm", "q8_rad", "Puma 560 only")
    args[args.index("--targets") + 1] = str(files["dir"] / "targets_rad.csv")
    refused(capsys, main(args), "q1_rad", "prismatic")


def test_compensate_refuses_an_identified_model_of_other_joint_kinds(files, tmp_path, capsys):
    chain = files["nominal"]
    revolute = SerialChain(chain.placements, ["revolute"] * 8, axes=chain.axes, joint_names=chain.joint_names,
                           name="all_revolute")
    revolute.save(tmp_path / "revolute.toml")
    args = compensate_args(files, "kinematic", tmp_path / "c.csv")
    args[args.index("--identified") + 1] = str(tmp_path / "revolute.toml")
    refused(capsys, main(args), "joint 1 of the identified robot is revolute", "prismatic")


def test_a_compensator_fitted_for_other_joint_units_is_refused(files, tmp_path, capsys):
    """A network fitted on the lift_arm (lift in mm) used with a robot whose joint 1 is revolute."""
    d = files["dir"]
    net = tmp_path / "net.json"
    assert main(["fit", "pisigma", "--robot", str(URDF), *LINKS, "--identified", str(d / "identified.toml"),
                 "--measurements", str(d / "m.csv"), "--out", str(net), "--epochs", "5"]) == EXIT_OK
    from invcal.compensate.workflow import WorkflowError, load_compensator

    with pytest.raises(WorkflowError, match="joint_units"):
        load_compensator(net, "pisigma", d / "identified.toml", 8, ("rad",) * 8)


# -------------------------------------------------------------------------------------------------- evaluate


def test_evaluate_a_chain(files, tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(compensate_args(files, "kinematic", out)) == EXIT_OK
    q, ids = read_joint_table(out, files["nominal"])
    # "measured" after compensation: the identified model (the real robot here) at the written joints
    after = tmp_path / "after.csv"
    write_measurements(after, Measurements(q, files["identified"].fk(q), ids, "after", True,
                                           joint_units=files["nominal"].joint_units))
    code = main(["evaluate", "--robot", str(URDF), *LINKS, "--targets", str(files["dir"] / "targets.csv"),
                 "--measurements", str(after), "--frame", "instrument", "--out", str(tmp_path / "eval")])
    assert code == EXIT_OK, capsys.readouterr().err
    rows = pd.read_csv(tmp_path / "eval" / "evaluation.csv")
    assert len(rows) == 60 and rows["position_error_mm"].max() < 1e-6


def test_evaluate_refuses_marker_measurements(files, tmp_path, capsys):
    q = files["q"][:4]
    T = files["identified"].fk(q)
    T[:, :3, :3] = np.nan
    path = tmp_path / "markers.csv"
    write_measurements(path, Measurements(q, T, ("p300", "p301", "p302", "p303"), "m", False,
                                          marker=("m1",) * 4, joint_units=files["nominal"].joint_units))
    refused(capsys, main(["evaluate", "--robot", str(URDF), *LINKS, "--targets", str(files["dir"] / "targets.csv"),
                          "--measurements", str(path), "--frame", "instrument"]), "column marker")
