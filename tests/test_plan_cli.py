"""``invcal plan``: the poses it writes, its record, and its refusals."""

import argparse
import contextlib
import io
import json

import numpy as np
import pandas as pd
import pytest
from conftest import mutate, refused

from invcal.cli import main
from invcal.cli import plan as plan_cli
from invcal.errors import EXIT_INTERRUPTED
from invcal.identify.design import information_matrices, region_jacobians
from invcal.identify.identification import PoseWeights
from invcal.measure.simulation import SimulationConfig
from invcal.model.puma560 import puma560
from invcal.model.robotfile import robot_to_toml

#: The study's centre pose (rad): a ±30° work region, where a plan's poses on the region's faces pay most.
AROUND = (0.436, -2.967, -0.175, 1.571, -1.187, 3.054)
PLANNED = ["plan", "puma560", "--poses", "30", "--candidates", "400", "--criterion", "I", "--seed", "3",
           "--around", ",".join(map(str, AROUND)), "--span-deg", "30"]


def run(argv):
    """``(status, stdout, stderr)`` of ``invcal ARGV`` (usable in module-scoped fixtures, unlike capsys)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def planned_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "poses.csv"
    code, stdout, stderr = run([*PLANNED, "--out", str(out)])
    assert code == 0, stderr
    return out, stdout, stderr


@pytest.fixture(scope="module")
def planned(planned_run):
    return planned_run[0]


def _sd(record_predicted):
    """The predicted SDs of one design, over all units: ``{name: sd in the name's unit}``."""
    units = {k: v for k, v in record_predicted.items() if k.startswith("parameter_sd_")}
    assert set(units) <= {"parameter_sd_mm", "parameter_sd_rad"}, units
    for key, values in units.items():  # every key's unit is each of its parameters' unit
        assert all(name.endswith("_" + key.rsplit("_", 1)[-1]) for name in values), (key, values)
    return {name: sd for values in units.values() for name, sd in values.items()}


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
    assert record["config"]["solver"] == "CLARABEL" == design["relaxation"]["solver"]
    assert record["config"]["noise_mm"] == SimulationConfig.cmm_position_sigma_mm
    plan, rand = record["predicted"]["plan"], record["predicted"]["random"]
    # the I-criterion minimises the mean predicted position variance over the region: the plan's predicted
    # accuracy is better than K random poses' of the region (by far, not by rounding: 0.0011 vs 0.0017 mm seen)
    assert plan["position_rms_mm"] < 0.8 * rand["position_rms_mm"]
    assert np.all(np.abs(q - np.array(AROUND)) <= np.radians(30) + 1e-12)  # inside the ±30° box
    assert set(_sd(plan)) == set(_sd(rand)) == set(record["config"]["free"])


def test_plan_reports_the_relative_gap(planned_run):
    """The relaxation's relative Kiefer-Wolfowitz gap is printed; the JSON has both, named."""
    planned, stdout, _ = planned_run
    relaxation = json.loads(planned.with_suffix(".json").read_text())["design"]["relaxation"]
    absolute, relative = relaxation["kiefer_wolfowitz_gap_absolute"], relaxation["kiefer_wolfowitz_gap_relative"]
    assert "gap" not in relaxation  # no unnamed gap
    assert relative == pytest.approx(absolute / abs(relaxation["value"]), rel=1e-12)  # I: gap / |value|
    assert 0 <= relative < 1e-3 and relative != pytest.approx(absolute)
    assert f"relative Kiefer-Wolfowitz gap {relative:.2g};" in stdout


def test_plan_prints_the_parameter_sds_in_mm_and_degrees(planned_run):
    """stderr has the predicted SDs as the JSON (mm; angles converted from rad to degrees), plan and random."""
    planned, _, stderr = planned_run
    record = json.loads(planned.with_suffix(".json").read_text())
    plan, rand = _sd(record["predicted"]["plan"]), _sd(record["predicted"]["random"])
    lines = {line.split()[0]: line.split() for line in stderr.splitlines() if line.startswith("    ")}
    assert lines.pop("parameter") == ["parameter", "unit", "plan", "random"]
    assert len(lines) == len(record["config"]["free"])
    for name in record["config"]["free"]:
        stem, unit = name.rsplit("_", 1)
        row = lines[stem]
        factor = 1.0 if unit == "mm" else np.degrees(1.0)
        assert row[1] == {"mm": "mm", "rad": "deg"}[unit]
        assert float(row[2]) == pytest.approx(plan[name] * factor, rel=5e-3)
        assert float(row[3]) == pytest.approx(rand[name] * factor, rel=5e-3)


def test_plan_position_accuracy_is_the_rms_over_the_region(planned_run):
    """``position_rms_mm`` = sqrt(mean over the region of the predicted 3-D position variance), recomputed
    from the written poses and the region's uniform candidates; the mean of the SDs is named as such."""
    planned, _, stderr = planned_run
    record = json.loads(planned.with_suffix(".json").read_text())
    model = puma560().with_hayati()
    names = model.error_names(True)
    free = np.array([n in record["config"]["free"] for n in names])
    args = argparse.Namespace(candidates_file=None, around=",".join(map(str, AROUND)), span_deg=30.0,
                              candidates=400)
    _, region, _, _, region_text = plan_cli._candidates(args, model, np.random.default_rng(3))
    assert len(region) == 200 and region_text == "the 200 uniform candidates of the ±30° box"
    w = PoseWeights(record["config"]["balance_mm_per_rad"]).diagonal()
    M = information_matrices(model, pd.read_csv(planned).to_numpy(), w, frames=True, free=free).sum(axis=0)
    C = np.linalg.inv(M / record["config"]["noise_mm"] ** 2)
    H = region_jacobians(model, region, frames=True, free=free)
    var = np.einsum("nij,jk,nik->n", H, C, H)
    plan = record["predicted"]["plan"]
    assert plan["position_rms_mm"] == pytest.approx(np.sqrt(var.mean()), rel=1e-6)
    assert plan["position_sd_mean_mm"] == pytest.approx(np.sqrt(var).mean(), rel=1e-6)
    assert plan["position_sd_mean_mm"] <= plan["position_rms_mm"] <= plan["position_sd_max_mm"]
    assert record["predicted"]["region"] == region_text
    assert (f"predicted position error {plan['position_rms_mm']:.4g} mm RMS over the region ({region_text})"
            in stderr)


def test_plan_says_the_joint_limits_are_inset(planned_run, capsys):
    _, _, stderr = planned_run
    assert plan_cli.LIMIT_INSET == 0.01
    assert "clipped to the joint limits inset by 1 % of their range" in stderr.splitlines()[0]
    assert main(["plan", "--help"]) == 0
    assert "inset by 1 % of their range" in " ".join(capsys.readouterr().out.split())


def test_plan_help_warns_the_poses_are_not_checked(capsys):
    assert main(["plan", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("NOT checked for collisions", "cable wrap", "the floor", "line of sight", "measuring volume",
                  "before running them on the robot"):
        assert words in text, words


def test_plan_refuses_too_few_region_candidates(tmp_path, capsys, monkeypatch):
    """--poses 30 --candidates 50: 25 uniform candidates cannot give 30 random poses to compare with; refused
    before any design work. 2K candidates pass the check (the design then runs: here interrupted, exit 130)."""
    import invcal.identify.design as design

    def no_design(*args, **kwargs):
        raise AssertionError("design work before the check")

    out = tmp_path / "p.csv"
    monkeypatch.setattr(design, "information_matrices", no_design)
    err = refused(capsys, main(["plan", "puma560", "--poses", "30", "--candidates", "50", "--out", str(out)]),
                  "--candidates 50", "25 of them are uniform", "--poses 30", "2K = 60")
    assert "half of the generated candidates" in err
    assert not out.exists() and not out.with_suffix(".json").exists()
    monkeypatch.undo()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(design, "exact_design", interrupted)
    assert main(["plan", "puma560", "--poses", "30", "--candidates", "60", "--out", str(out)]) == EXIT_INTERRUPTED
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_plan_tracker_default_noise_counts_the_range_term(tracker_runs):
    """The tracker's default noise: 10 µm + 6 µm/m at 2.5 m = 25 µm, from the simulation's defaults."""
    record = json.loads(tracker_runs["plan_tool_mm"].with_suffix(".json").read_text())
    expected = SimulationConfig.tracker_sigma_mm + SimulationConfig.tracker_sigma_mm_per_m * 2.5
    assert record["config"]["noise_mm"] == pytest.approx(expected, rel=1e-12)
    assert record["config"]["noise_mm"] == pytest.approx(0.025, rel=1e-12)
    assert plan_cli.NOISE_MM["tracker"] == record["config"]["noise_mm"]


def test_plan_help_gives_the_tracker_noise_at_its_range(capsys):
    assert main(["plan", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "tracker 0.025 = 0.01 mm + 0.006 mm/m of range at 2.5 m" in text


def test_plan_tracker_needs_the_reflector_offset(tmp_path, capsys):
    out = tmp_path / "p.csv"
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--candidates", "200", "--instrument", "tracker",
                          "--out", str(out)]), "--instrument tracker", "reflector", "--tool-mm X,Y,Z")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--tool-mm", "1,2", "--out", str(out)]),
            "--tool-mm", "'1,2'")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--tool-mm", "1,2,nan", "--out", str(out)]),
            "--tool-mm")
    assert not out.exists() and not out.with_suffix(".json").exists()


def _identified_free_names(parameters_csv, names):
    """identify's freed parameters in the plan's names.

    ``parameters.csv`` lays them out as rows ``link, parameter, unit`` (``2, beta, rad``; ``1, theta_offset,
    rad``; ``base, x, mm``), the plan (and the library) as ``error_names(frames=True)`` (``dbeta2_rad``,
    ``dtheta1_rad``, ``dbase_x_mm``): the same parameters in the same order, named differently (theta_offset is
    dtheta), so the rows map to the names one to one (checked here, name by name).
    """
    rows = pd.read_csv(parameters_csv, dtype={"link": str})
    renamed = {"theta_offset": "theta"}
    mapped = [f"d{renamed.get(p, p)}{link}_{u}" if link.isdigit() else f"d{link}_{p}_{u}"
              for link, p, u in zip(rows["link"], rows["parameter"], rows["unit"])]
    assert mapped == list(names)  # the layouts agree row by row
    return [n for n, f in zip(mapped, rows["free"]) if f]


@pytest.fixture(scope="module")
def tracker_runs(tmp_path_factory):
    """Simulated tracker data, identified with a robot file whose [tool] is the set-up's reflector, and the
    plans on the same nominal reflector: with --tool-mm on the built-in robot, and from the robot file."""
    folder = tmp_path_factory.mktemp("tracker")
    measured = folder / "tracker.csv"
    assert main(["simulate", "--instrument", "tracker", "--seed", "1", "--points", "random:60",
                 "--out", str(measured)]) == 0
    reflector = json.loads(measured.with_suffix(".json").read_text())["config"]["simulation"]["tool_position_mm"]
    tool = np.eye(4)
    tool[:3, 3] = reflector
    robot_file = folder / "puma_reflector.toml"
    robot_file.write_text(robot_to_toml(puma560().with_frames(None, tool)))
    code, _, err = run(["identify", str(robot_file), str(measured), "--out", str(folder / "identified")])
    assert code == 0, err
    common = ["--poses", "27", "--candidates", "200", "--instrument", "tracker", "--seed", "2"]
    runs = {"reflector": reflector, "identified": folder / "identified" / "parameters.csv"}
    for label, argv in (("plan_tool_mm", ["puma560", "--tool-mm", ",".join(map(repr, reflector))]),
                        ("plan_robot_file", [str(robot_file)])):
        runs[label] = folder / f"{label}.csv"
        code, _, err = run(["plan", *argv, *common, "--out", str(runs[label])])
        assert code == 0, err
    return runs


def test_plan_frees_what_identify_frees_on_tracker_data(tracker_runs):
    """What is planned is what is identified: on a tracker, the reflector's position is identified (27
    parameters of the Puma 560 with Hayati's beta2, not 25), and the plan frees exactly identify's names."""
    names = puma560().with_hayati().error_names(True)
    identified = _identified_free_names(tracker_runs["identified"], names)
    assert len(identified) == 27 and {"dtool_x_mm", "dtool_y_mm", "dtool_z_mm"} <= set(identified)
    for label in ("plan_tool_mm", "plan_robot_file"):
        config = json.loads(tracker_runs[label].with_suffix(".json").read_text())["config"]
        assert config["free"] == identified, label
        assert config["tool_point"] is True
        assert config["tool_mm"] == pytest.approx(tracker_runs["reflector"], abs=1e-9)


def test_plan_solver_and_cmm_tool_offset(tmp_path, capsys):
    """--solver is passed to the design and recorded; --tool-mm sets a CMM's tool frame (not a point)."""
    out = tmp_path / "p.csv"
    assert main(["plan", "puma560", "--poses", "30", "--candidates", "200", "--solver", "scs", "--tool-mm",
                 "0,0,100", "--out", str(out)]) == 0
    assert "solver SCS" in capsys.readouterr().err
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["config"]["solver"] == "SCS" == record["design"]["relaxation"]["solver"]
    assert record["design"]["relaxation"]["status"].startswith("optimal")
    assert record["config"]["tool_mm"] == [0.0, 0.0, 100.0] and record["config"]["tool_point"] is False


def test_plan_refuses_a_solver_not_installed(tmp_path, capsys):
    import cvxpy as cp

    out = tmp_path / "p.csv"
    missing = [s for s in plan_cli.SOLVERS if s not in cp.installed_solvers()]
    assert {"CLARABEL", "SCS"} <= set(plan_cli.SOLVERS) - set(missing)
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--solver", "NOSUCH", "--out", str(out)]),
            "--solver", "invalid choice")
    if not missing:
        pytest.skip("every solver plan offers is installed here")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--solver", missing[0], "--out", str(out)]),
            f"--solver {missing[0]}", "not installed", "CLARABEL")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_planned_poses_feed_simulate(planned, tmp_path):
    out = tmp_path / "m.csv"
    assert main(["simulate", "--joints", str(planned), "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 30


def test_plan_refuses_bad_input(tmp_path, capsys, planned):
    out = tmp_path / "p.csv"
    refused(capsys, main(["plan", "puma560", "--poses", "4", "--candidates", "200", "--out", str(out)]),
            "--poses 4", "free parameters")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--around", "0,1", "--out", str(out)]),
            "--around", "6 joints")
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--out", str(planned)]), str(planned))
    bad = tmp_path / "cand.csv"
    bad.write_text(mutate(planned.read_text(), 2, "q3_rad", "x"))
    refused(capsys, main(["plan", "puma560", "--poses", "30", "--candidates-file", str(bad), "--out", str(out)]),
            str(bad), "q3_rad")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_plan_counts_measured_coordinates_not_poses(tmp_path, capsys):
    """A CMM pose measures 6 coordinates: 8 poses (48 rows) can determine the 30 free parameters and are planned;
    4 poses (24 rows) cannot and are refused before any design work (exit 2, nothing written)."""
    out = tmp_path / "eight.csv"
    assert main(["plan", "puma560", "--poses", "8", "--candidates", "200", "--seed", "1",
                 "--around", ",".join(map(str, AROUND)), "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 8
    four = tmp_path / "four.csv"
    assert main(["plan", "puma560", "--poses", "4", "--candidates", "200", "--seed", "1",
                 "--around", ",".join(map(str, AROUND)), "--out", str(four)]) == 2
    assert "cannot determine" in capsys.readouterr().err and not four.exists()
