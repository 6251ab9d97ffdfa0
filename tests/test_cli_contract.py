"""The command-line contract: outputs checked first, one-line refusals, documented exit statuses, no silent
bad output, interrupts that leave nothing half-written, and a frame that is never guessed."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import refused, write_targets

from invcal import DHRobot, puma560
from invcal.cli import main
from invcal.errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_PARTIAL
from invcal.measure.measurements import (
    Measurements,
    read_pose_table,
    write_measurements,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cmm(tmp_path_factory):
    """CMM measurements of the simulated Puma 560 (in robot coordinates, as the paper's) and their identification."""
    d = tmp_path_factory.mktemp("cmm")
    assert main(["simulate", "--out", str(d / "m.csv"), "--seed", "11"]) == 0
    assert main(["identify", "puma560", str(d / "m.csv"), "--out", str(d / "id")]) == 0
    m = pd.read_csv(d / "m.csv")
    sel = m.iloc[5::24]
    q0 = sel[[f"q{j}_rad" for j in range(1, 7)]].to_numpy()
    write_targets(d / "targets.csv", puma560().fk(q0), ids=list(sel.point_id))
    return d


# ------------------------------------------------------------------ outputs checked before any work
def test_every_output_is_checked_before_any_work(cmm, tmp_path, capsys):
    ident = str(cmm / "id" / "identified.toml")
    taken = tmp_path / "taken.csv"
    taken.write_text("keep me\n")
    under_file = str(taken / "x.csv")  # a path whose folder is a file
    cases = [
        ["simulate", "--out", str(taken)],
        ["simulate", "--out", under_file],
        ["fit", "pisigma", "--robot", "puma560", "--identified", ident, "--measurements", str(cmm / "m.csv"),
         "--out", str(taken)],
        ["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--frame", "instrument",
         "--targets", str(cmm / "targets.csv"), "--out", str(taken)],
        ["evaluate", "--robot", "puma560", "--targets", str(cmm / "targets.csv"), "--measurements",
         str(cmm / "m.csv"), "--out", str(taken)],
        ["export-urdf", ident, str(taken)],
        ["robot", "export", "puma560", str(taken)],
        ["reproduce", "--out", str(taken)],
        ["sweep", "weights", "--out", str(taken)],
    ]
    for argv in cases:
        refused(capsys, main(argv), str(taken))
        assert taken.read_text() == "keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.csv"]


def test_usage_errors_are_one_line_and_version_prints(capsys):
    refused(capsys, main(["compensate", "--robot", "puma560"]), "invcal compensate: error:", "--help")
    refused(capsys, main(["nonsense"]), "invalid choice")
    assert main(["--version"]) == EXIT_OK
    assert capsys.readouterr().out.startswith("invcal ")


# ------------------------------------------------------------------ input files
def test_semicolon_and_tab_files_read_as_commas_and_a_header_without_separators_is_refused(tmp_path):
    robot = puma560()
    q = np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]])
    T = robot.fk(q)
    tables = {}
    for name, sep in (("comma", ","), ("semicolon", ";"), ("tab", "\t")):
        write_targets(tmp_path / f"{name}.csv", T, q=q, delimiter=sep)
        tables[name] = read_pose_table(tmp_path / f"{name}.csv", robot, joints="optional", kind="targets")
    for name in ("semicolon", "tab"):
        np.testing.assert_array_equal(tables[name].T, tables["comma"].T)
        np.testing.assert_array_equal(tables[name].q, tables["comma"].q)
    # a European export: semicolons and decimal commas; the number is named, not misread
    text = (tmp_path / "semicolon.csv").read_text().replace(".", ",")
    (tmp_path / "decimal_comma.csv").write_text(text)
    with pytest.raises(ValueError, match=r"row 1 \(line 2\), column q1_rad: not a number: .0,43"):
        read_pose_table(tmp_path / "decimal_comma.csv", robot, joints="optional", kind="targets")
    (tmp_path / "spaces.csv").write_text("point_id x_mm y_mm\nt1 1 2\n")
    with pytest.raises(ValueError, match="line 1: the header has no field separator"):
        read_pose_table(tmp_path / "spaces.csv", robot, joints="optional", kind="targets")


def test_duplicate_target_ids_are_refused_at_compensate(cmm, tmp_path, capsys):
    T = puma560().fk(np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]]))
    write_targets(tmp_path / "dup.csv", T, ids=["a", "a"])
    out = tmp_path / "q.csv"
    code = main(["compensate", "--robot", "puma560", "--identified", str(cmm / "id" / "identified.toml"),
                 "--method", "kinematic", "--frame", "instrument", "--targets", str(tmp_path / "dup.csv"),
                 "--out", str(out)])
    refused(capsys, code, "dup.csv", "row 2", "column point_id", "'a'")
    assert not out.exists()


def test_an_unknown_robot_key_suggests_the_known_one(tmp_path, capsys):
    puma560().save(tmp_path / "r.toml")
    text = (tmp_path / "r.toml").read_text().replace("alpha_rad", "alpha_rd", 1)
    (tmp_path / "bad.toml").write_text(text)
    refused(capsys, main(["robot", "show", str(tmp_path / "bad.toml")]), "bad.toml", "joint 1",
            "unknown key 'alpha_rd'", "did you mean 'alpha_rad'?")


def test_export_urdf_takes_built_in_names(tmp_path):
    assert main(["export-urdf", "puma560", str(tmp_path / "puma.urdf")]) == EXIT_OK
    assert (tmp_path / "puma.urdf").read_text().startswith("<?xml")


# ------------------------------------------------------------------ no silent bad output
def test_simulate_refuses_an_area_with_nothing_reachable(tmp_path, capsys):
    out = tmp_path / "m.csv"
    refused(capsys, main(["simulate", "--out", str(out), "--scale", "100"]), "--scale 100", "reachable")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_unreachable_targets_keep_their_status_and_exit_3(cmm, tmp_path, capsys):
    T = puma560().fk(np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]]))
    far = T[:1].copy()
    far[0, :3, 3] = [1200.0, 0.0, 0.0]  # 1.2 m from the base: beyond the Puma's 0.9 m reach
    write_targets(tmp_path / "t.csv", np.concatenate([T, far]), ids=["near1", "near2", "far"])
    out = tmp_path / "q.csv"
    capsys.readouterr()
    code = main(["compensate", "--robot", "puma560", "--identified", str(cmm / "id" / "identified.toml"),
                 "--method", "optimisation", "--frame", "instrument", "--targets", str(tmp_path / "t.csv"),
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == EXIT_PARTIAL, err
    assert "1 of 3 targets not compensated" in err and "no_nominal_solution" in err
    df = pd.read_csv(out, keep_default_na=False)
    assert list(df.status) == ["converged", "converged", "no_nominal_solution"]
    row = df.set_index("point_id").loc["far"]
    assert all(row[f"q{j}_rad"] == "" for j in range(1, 7))  # unknown joints are empty, never "nan"
    assert "nan" not in out.read_text().lower()
    help_text = subprocess.run([sys.executable, "-m", "invcal", "compensate", "--help"], capture_output=True,
                               text=True).stdout
    assert "no_nominal_solution:" in help_text and "exit status 0 when every target" in help_text


# ------------------------------------------------------------------ the frame is never guessed
def test_default_options_on_base_frame_measurements_refuse_then_compensate_to_model_accuracy(cmm, tmp_path, capsys):
    """identify (frames by default), then compensate with default options: a one-line refusal naming
    --frame; told the frame, the identified model reaches every target to its solver tolerance."""
    ident = str(cmm / "id" / "identified.toml")
    out = tmp_path / "q.csv"
    capsys.readouterr()
    code = main(["compensate", "--robot", "puma560", "--identified", ident, "--method", "optimisation",
                 "--targets", str(cmm / "targets.csv"), "--out", str(out)])
    refused(capsys, code, "--frame instrument", "--frame base")
    assert not out.exists()
    assert main(["compensate", "--robot", "puma560", "--identified", ident, "--method", "optimisation",
                 "--frame", "instrument", "--targets", str(cmm / "targets.csv"), "--out", str(out)]) == EXIT_OK
    df = pd.read_csv(out)
    identified = DHRobot.load(ident)
    q = df[[f"q{j}_rad" for j in range(1, 7)]].to_numpy()
    targets = read_pose_table(cmm / "targets.csv", puma560(), joints="optional", kind="targets")
    reached = identified.fk(q)
    # the identified model's own pose at the corrected joints is the target (the LM tolerance is 1e-9 mm)
    assert np.linalg.norm(reached[:, :3, 3] - targets.T[:, :3, 3], axis=1).max() < 1e-6


def test_evaluate_warns_when_the_targets_look_like_the_other_frame(tmp_path, capsys):
    """An identified base 2 m away: base-frame targets evaluated as instrument-frame ones are off by metres."""
    robot = puma560()
    base = np.eye(4)
    base[:3, 3] = [2000.0, -500.0, 300.0]
    identified = robot.with_frames(base, np.eye(4))
    identified.save(tmp_path / "id.toml")
    q = np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170], [30, -165, -8, 80, -70, 160]])
    ids = ("a", "b", "c")
    write_measurements(tmp_path / "after.csv", Measurements(q, identified.fk(q), ids))
    write_targets(tmp_path / "base_targets.csv", robot.fk(q), ids=list(ids))
    common = ["evaluate", "--robot", "puma560", "--identified", str(tmp_path / "id.toml"), "--targets",
              str(tmp_path / "base_targets.csv"), "--measurements", str(tmp_path / "after.csv")]
    assert main(common + ["--frame", "base"]) == EXIT_OK
    assert "warning" not in capsys.readouterr().err
    assert main(common + ["--frame", "instrument", "--out", str(tmp_path / "ev")]) == EXIT_OK
    err = capsys.readouterr().err
    assert "warning: the targets look like they are in the base frame" in err
    assert "Warning:" in (tmp_path / "ev" / "evaluation.md").read_text()


# ------------------------------------------------------------------ interrupts
class _Study:
    """A stand-in study: writes one file, then is interrupted or not."""

    def __init__(self, name, interrupt):
        self.name, self.interrupt = name, interrupt

    def compute(self, out, seed, quick):
        path = Path(out) / f"{self.name}.csv"
        path.write_text("x\n1\n")
        if self.interrupt:
            raise KeyboardInterrupt
        return [path]


def test_reproduce_interrupted_leaves_the_folder_as_it_was(tmp_path, monkeypatch, capsys):
    from invcal.study import reproduce as rep

    out = tmp_path / "results"
    out.mkdir()
    (out / "table3.csv").write_text("previous run\n")
    (out / "benchmarks.csv").write_text("not reproduce's\n")
    monkeypatch.setattr(rep, "STUDIES", (("table3", _Study("table3", False)), ("fig4", _Study("fig4", True))))
    tuning = str(Path(__file__).resolve().parents[1] / "results" / "tuning.csv")
    assert main(["reproduce", "--out", str(out), "--tuning", tuning]) == EXIT_INTERRUPTED
    assert capsys.readouterr().err.strip().splitlines()[-1] == "invcal: interrupted; nothing written"
    assert (out / "table3.csv").read_text() == "previous run\n"  # not half-replaced
    assert sorted(p.name for p in out.iterdir()) == ["benchmarks.csv", "table3.csv"]
    assert [p.name for p in tmp_path.iterdir()] == ["results"]  # no temporary folder left
    # a complete run moves its files in and keeps the others
    monkeypatch.setattr(rep, "STUDIES", (("table3", _Study("table3", False)),))
    monkeypatch.setattr(rep, "write_report", lambda out, seed, seconds, quick: _write(Path(out) / "REPORT.md"))
    assert main(["reproduce", "--out", str(out), "--tuning", tuning]) == EXIT_OK
    assert (out / "table3.csv").read_text() == "x\n1\n" and (out / "benchmarks.csv").exists()
    assert (out / "REPORT.md").exists() and (out / "reproduce.json").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["results"]


def _write(path):
    path.write_text("report\n")
    return path


def test_every_documented_status_is_in_the_readme():
    from invcal.compensate.base import STATUS_MEANINGS
    from invcal.errors import EXIT_STATUSES

    readme = (ROOT / "README.md").read_text()
    section = readme.split("### Exit statuses and errors", 1)[1].split("\n## ", 1)[0]
    for code in EXIT_STATUSES:
        assert f"| {code} |" in section
    for status in STATUS_MEANINGS:
        assert f"`{status}`" in section


def _commands():
    from invcal.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name, parser in sub.choices.items():
        nested = [a for a in parser._actions if isinstance(a, type(sub))]
        if nested:
            for inner, p in nested[0].choices.items():
                yield f"{name} {inner}", p
        else:
            yield name, parser


def test_every_option_has_help_and_is_in_the_readme_synopsis():
    readme = (ROOT / "README.md").read_text()
    synopsis = readme.split("## Command line", 1)[1].split("```", 2)[1]
    for name, parser in _commands():
        lines = [line for line in synopsis.splitlines()]
        start = next(k for k, line in enumerate(lines) if line.startswith(f"invcal {name} ") or line == f"invcal {name}")
        block = [lines[start]] + [line for line in lines[start + 1:]][: next(
            (k for k, line in enumerate(lines[start + 1:]) if line.startswith("invcal ")), len(lines))]
        text = " ".join(block)
        for action in parser._actions:
            if action.dest == "help":
                continue
            assert action.help, f"invcal {name}: {action.option_strings or action.dest} has no help text"
            for option in action.option_strings:
                if option.startswith("--"):
                    assert option in text, f"README synopsis of invcal {name} lacks {option}"


def test_paths_the_file_system_refuses_are_one_line(tmp_path, capsys):
    long_name = str(tmp_path / ("a" * 300 + ".csv"))  # longer than any file system's 255-byte name limit
    refused(capsys, main(["simulate", "--out", long_name]), "--out")
    refused(capsys, main(["robot", "show", long_name]), "a" * 20)
    refused(capsys, main(["robot", "export", "puma560", "/proc/invcal.toml"]), "/proc")  # not writable, even as root
    assert not any(tmp_path.iterdir())


def test_a_correction_the_identified_model_predicts_worse_is_not_reported_ok():
    """A fixed procedure that ran ("ok") but moves the robot away from the target is not a compensation:
    compensate_targets marks it "not_improved" and keeps the nominal joints; a real correction passes."""
    from invcal import puma560_actual
    from invcal.compensate.base import CompensationResult, Compensator
    from invcal.compensate.optimisation import KinematicCalibration
    from invcal.compensate.workflow import compensate_targets

    class Overshoot(Compensator):
        """Every joint 0.05 rad off: 'ok', as a Newton step far outside where it holds would be."""

        def compensate(self, T_desired, q0):
            dq = np.full_like(q0, 0.05)
            return CompensationResult.build("overshoot", q0, dq, np.full(len(q0), "ok"), np.ones(len(q0), int))

    identified = puma560_actual()
    q0 = np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]])
    T = puma560().fk(q0)
    bad = compensate_targets(Overshoot(), identified, T, q0, ("a", "b"))
    assert list(bad.status) == ["not_improved", "not_improved"]
    np.testing.assert_array_equal(bad.q, q0)
    assert np.isnan(bad.dq).all()
    good = compensate_targets(KinematicCalibration(identified), identified, T, q0, ("a", "b"))
    assert list(good.status) == ["converged", "converged"]
    assert np.abs(good.predicted[:, :3]).max() < 1e-6  # the identified model reaches its targets


def test_config_is_checked_even_when_the_targets_give_joints(cmm, tmp_path, capsys):
    q = np.radians([[25, -170, -10, 90, -68, 175]])
    write_targets(tmp_path / "t.csv", puma560().fk(q), q=q)
    code = main(["compensate", "--robot", "puma560", "--identified", str(cmm / "id" / "identified.toml"),
                 "--method", "kinematic", "--frame", "instrument", "--targets", str(tmp_path / "t.csv"),
                 "--out", str(tmp_path / "q.csv"), "--config", "NOPE"])
    refused(capsys, code, "--config 'NOPE'")
