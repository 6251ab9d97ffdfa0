"""``invcal identify``'s command-line contract: every refusal one line (exit 2, nothing written), a failed
solve writes report.md only (exit 1), Ctrl-C exits 130 with nothing written, and the report says what it
should (the free set's condition number, large moves, what "before" means, what the registration did).

Small simulated data throughout (40-60 poses), so the whole file runs in well under a minute.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from invcal import puma560
from invcal.cli import main
from invcal.errors import InputError
from invcal.identify.identifiability import UNEXCITED_FRACTION, unexcited_joints
from invcal.identify.identification import (
    IdentificationInputError,
    TooFewMeasurementsError,
    identify,
    identify_linear,
)
from invcal.measure.datasets import simulate_dataset
from invcal.measure.measurements import Measurements, write_measurements
from invcal.measure.registration import RegistrationError, register
from invcal.measure.simulation import SimulationConfig, tracker_setup


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """CMM poses (40, random in the paper's area), tracker positions (60), and the 288-pose grid's first rows."""
    d = tmp_path_factory.mktemp("contract")
    cmm = simulate_dataset(2, SimulationConfig(), points="random:40")
    write_measurements(d / "cmm.csv", cmm.measurements)
    tracker = simulate_dataset(3, tracker_setup(np.random.default_rng(3)), points="random:60")
    write_measurements(d / "tracker.csv", tracker.measurements)
    grid = simulate_dataset(2, SimulationConfig()).measurements
    write_measurements(d / "five.csv", grid.subset(np.arange(5)))
    write_measurements(d / "line.csv", grid.subset(np.arange(15)))  # the grid's first 15 rows: flange on one line
    write_measurements(d / "nine.csv", tracker.measurements.subset(np.arange(9)))
    return {"dir": d, "cmm": cmm, "tracker": tracker}


def refused(capsys, argv, *needles):
    """Run ``invcal argv``: exit 2, exactly one line on stderr containing every needle; returns the line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("invcal: error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# ---------------------------------------------------------------- 1. --out checked before any work
def test_out_that_is_a_file_or_unwritable_is_refused_before_any_work(files, tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_text("mine\n")
    # the measurement file does not even exist: --out is judged first
    refused(capsys, ["identify", "puma560", str(tmp_path / "missing.csv"), "--out", str(taken)], "is a file")
    assert taken.read_text() == "mine\n"
    refused(capsys, ["identify", "puma560", str(files["dir"] / "cmm.csv"), "--out", str(taken / "sub")],
            "is a file, not a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    if os.geteuid() != 0:  # root may write anywhere: the permission check cannot fail for it
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        try:
            refused(capsys, ["identify", "puma560", str(files["dir"] / "cmm.csv"), "--out", str(locked)],
                    "not writable")
            assert list(locked.iterdir()) == []
        finally:
            locked.chmod(0o700)


# ---------------------------------------------------------------- 2. too few poses, registration failures
def test_too_few_measurements_say_how_many_are_needed(files, tmp_path, capsys):
    d = files["dir"]
    refused(capsys, ["identify", "puma560", str(d / "five.csv"), "--out", str(tmp_path / "a")],
            "5 poses give 30 measured coordinates", "the 30 free parameters need more than 30", "at least 6 poses")
    refused(capsys, ["identify", "puma560", str(d / "nine.csv"), "--out", str(tmp_path / "b")],
            "9 positions give 27 measured coordinates", "the 27 free parameters", "at least 10 positions")
    assert not list(tmp_path.iterdir())
    with pytest.raises(TooFewMeasurementsError):  # an InputError in the library too
        identify(puma560().with_hayati(), files["cmm"].measurements.subset(np.arange(2)), frames=True)


def test_a_registration_failure_is_one_line(files, tmp_path, capsys):
    refused(capsys, ["identify", "puma560", str(files["dir"] / "line.csv"), "--out", str(tmp_path / "o")],
            "line.csv: registration of the nominal model", "on one line")
    assert not (tmp_path / "o").exists()
    q = np.zeros((4, 6))
    q[:, 0] = np.linspace(0.0, 0.3, 4)
    with pytest.raises(RegistrationError, match="at least 3 points"):
        register(puma560(), q[:2], puma560().fk(q[:2])[:, :3, 3])
    assert issubclass(RegistrationError, InputError)


# ---------------------------------------------------------------- 3. a joint that never moves
def held_joint_measurements(data, joint, jitter_rad):
    """``data``'s poses re-measured (noise-free) with ``joint`` (0-based) held, its reading jittering by ``jitter_rad``."""
    q = data.measurements.q.copy()
    q[:, joint] = q[0, joint] + jitter_rad * np.random.default_rng(0).standard_normal(len(q))
    T = data.robot.measured_frame(q)
    if not data.measurements.orientation:
        T[:, :3, :3] = np.nan
    return Measurements(q, T, data.measurements.point_id, "held.csv", data.measurements.orientation)


def test_a_joint_that_never_moves_has_its_parameters_held_and_said(files, tmp_path, capsys):
    """Joint 4 held (an encoder jittering by 1e-5 rad): the parameters only its motion separates stay at nominal.

    Before, the near-redundant parameters stayed free and IPOPT ran its 3000 iterations; now they are held
    and named (on stderr and in report.md), and the solve converges in a few iterations.
    """
    meas = held_joint_measurements(files["cmm"], 3, 1e-5)
    assert [u.joint for u in unexcited_joints(puma560(), meas.q)] == [4]
    write_measurements(tmp_path / "held.csv", meas)
    out = tmp_path / "id"
    assert main(["identify", "puma560", str(tmp_path / "held.csv"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    held = ["da4_mm", "dalpha4_rad", "dd5_mm", "dtheta5_rad"]
    assert "joint 4" in err and all(name in err for name in held)
    report = (out / "report.md").read_text()
    assert "not moving in the measurements: joint 4" in report and all(name in report for name in held)
    res = identify(puma560().with_hayati(), meas, frames=True)
    assert res.success and res.iterations < 50 and res.extra["unexcited_held"] == held
    # the tolerance is relative to the joint's range: twice it is a moving joint, half of it is not
    span = puma560().upper[3] - puma560().lower[3]
    for factor, flagged in ((2.0, False), (0.5, True)):
        q = meas.q.copy()
        q[:, 3] = np.linspace(0.0, factor * UNEXCITED_FRACTION * span, len(q))
        assert bool(unexcited_joints(puma560(), q)) == flagged


def test_parameters_the_data_cannot_determine_are_refused_before_solving(files, tmp_path, capsys):
    """Four poses measured ten times each: 240 coordinates, but at most 24 independent ones for 30 parameters."""
    data = files["cmm"]
    rows = np.repeat(np.arange(4), 10)
    meas = data.measurements.subset(rows)
    T = meas.T.copy()
    T[:, :3, 3] += np.random.default_rng(5).normal(0.0, 0.002, (len(rows), 3))  # repeated readings differ
    write_measurements(tmp_path / "four.csv", Measurements(meas.q, T, tuple(f"p{k}" for k in range(len(rows)))))
    line = refused(capsys, ["identify", "puma560", str(tmp_path / "four.csv"), "--out", str(tmp_path / "o")],
                   "four.csv: the 40 poses do not determine the 30 free parameters (rank 24 of 30",
                   "6 combinations of")
    assert "dbase_x_mm" in line and "da1_mm" in line  # who is in them is named
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------- 4. a failed solve writes report.md only
def test_a_failed_solve_writes_only_the_report(files, tmp_path, monkeypatch, capsys):
    from invcal.identify import identification

    real = identification.identify
    monkeypatch.setattr(identification, "identify", lambda *a, **k: real(*a, **k, max_iter=1))
    out = tmp_path / "id"
    assert main(["identify", "puma560", str(files["dir"] / "cmm.csv"), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "Maximum_Iterations_Exceeded" in err and "only" in err and "were written (they say why)" in err
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["success"] is False
    report = (out / "report.md").read_text()
    assert "The identification failed (Maximum_Iterations_Exceeded)" in report and "no `identified.toml`" in report


# ---------------------------------------------------------------- 5.-7. what report.md and stderr say
def test_report_gives_the_free_sets_condition_number_and_what_before_means(files, tmp_path, capsys):
    out = tmp_path / "id"
    assert main(["identify", "puma560", str(files["dir"] / "cmm.csv"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    report = (out / "report.md").read_text()
    line = next(x for x in report.splitlines() if x.startswith("- condition number of the 30 free parameters"))
    assert "inf" not in line and float(line.split(": ")[1].split()[0]) < 1e3
    # 6. the registration's iterations are the alternating solve's, and whether it converged is said
    assert "the alternating solve (tool point by linear least squares, then the base by Kabsch" in report
    assert "converged in" in report
    # 7. CMM poses, robot file without [base]: in the robot's frame, so the nominal model as given is the "before"
    summary = captured.out
    assert "(nominal model as given, no registration) -> " in summary
    assert "(nominal model registered onto the measurements) -> " in summary and "(identified)" in summary
    # the frame convention, in a sentence naming what it holds
    assert "the identified base is the frame in which the nominal first link is exact" in report
    assert "held at nominal here: `dd1_mm`, `dtheta1_rad`, `da6_mm`, `dd6_mm`, `dalpha6_rad`, `dtheta6_rad`" in report
    # 5. Table 2's errors reach 18 mrad: more than 5 scales, said with the scale, on stderr and in the report
    assert "more than 5 variable scales (1 mm for lengths, 1 mrad for angles)" in captured.err
    assert "more than 5 variable scales" in report


def test_tracker_report_has_no_meaningless_before_and_warns_of_a_far_tool_point(files, tmp_path, capsys):
    """Position-only data in the tracker's frame: no "nominal as given"; a robot file whose [tool] is 40 mm off."""
    tool = np.array(files["tracker"].robot.config.tool_position_mm) + [40.0, 0.0, 0.0]
    robot = puma560().with_frames(None, np.r_[tool, 1.0, 0.0, 0.0, 0.0], tool_point=True).renamed("puma560")
    robot.save(tmp_path / "robot.toml")
    out = tmp_path / "id"
    assert main(["identify", str(tmp_path / "robot.toml"), str(files["dir"] / "tracker.csv"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "as given" not in captured.out and "(nominal model registered onto the measurements)" in captured.out
    assert "the tool point moved" in captured.err and "from the robot file's [tool]" in captured.err
    report = (out / "report.md").read_text()
    assert "no error is given for the nominal model as it stands" in report
    assert "the tool point moved" in report


def test_warnings_for_a_poorly_determined_free_set(files):
    from invcal.identify.identification import _warnings

    res = identify(puma560().with_hayati(), files["cmm"].measurements, frames=True)
    res.extra["condition_number"] = 5e3
    lines = _warnings(res, res.model.tool[:3, 3], None)
    assert any("condition number 5e+03" in line and "above 1000" in line for line in lines)


def test_registration_says_when_it_stopped_at_its_cap(files):
    data = files["tracker"]
    reg = register(puma560(), data.measurements.q, data.measurements.positions, max_iter=2)
    assert not reg.converged and "stopped at its cap of 2 iterations without converging" in reg.describe()
    reg = register(puma560(), data.measurements.q, data.measurements.positions)
    assert reg.converged and "converged in" in reg.describe()


# ---------------------------------------------------------------- 8. Ctrl-C during IPOPT
SLOW = textwrap.dedent('''
    """invcal identify with an IPOPT that never converges (tolerances 0), saying on stderr when it starts."""
    import sys

    import casadi

    _real = casadi.nlpsol


    class _Slow:
        def __init__(self, solver):
            self.solver = solver

        def __call__(self, **kw):
            print("SOLVING", file=sys.__stderr__, flush=True)
            return self.solver(**kw)

        def stats(self):
            return self.solver.stats()


    def _nlpsol(name, plugin, nlp, opts):
        opts = dict(opts, **{"ipopt.tol": 1e-300, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 10**7,
                             "ipopt.tiny_step_tol": 0.0, "ipopt.tiny_step_y_tol": 0.0})
        return _Slow(_real(name, plugin, nlp, opts))


    casadi.nlpsol = _nlpsol
    from invcal.cli import main

    sys.exit(main(sys.argv[1:]))
''')


def test_ctrl_c_during_the_solve_exits_130_with_nothing_written(files, tmp_path):
    script = tmp_path / "slow.py"
    script.write_text(SLOW)
    out = tmp_path / "id"
    proc = subprocess.Popen([sys.executable, str(script), "identify", "puma560", str(files["dir"] / "cmm.csv"),
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        before = []
        while True:  # wait until IPOPT runs (it would run for ever)
            line = proc.stderr.readline()
            assert line, "".join(before)
            before.append(line)
            if line.startswith("SOLVING"):
                break
        time.sleep(0.5)  # well inside the solve
        proc.send_signal(signal.SIGINT)
        stdout, rest = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, "".join(before) + rest
    assert rest.splitlines() == ["invcal: interrupted; nothing written"]  # not a solver failure, no CasADi noise
    assert stdout == "" and not out.exists()


LOST_INTERRUPT = textwrap.dedent('''
    """invcal identify with a Ctrl-C at the objective's eighth evaluation whose KeyboardInterrupt gets lost."""
    import signal
    import sys

    from invcal.identify import least_squares

    _real = least_squares.BatchedObjective._value_at
    calls = []


    def _value_at(self, x):
        calls.append(1)
        if len(calls) == 8:
            try:  # the watch's handler runs (the objective is marked failed), its exception is swallowed,
                signal.raise_signal(signal.SIGINT)  # as when the signal lands in glue code between callbacks
            except KeyboardInterrupt:
                pass
        return _real(self, x)


    least_squares.BatchedObjective._value_at = _value_at
    from invcal.cli import main

    sys.exit(main(sys.argv[1:]))
''')


def test_ctrl_c_whose_exception_is_lost_still_prints_one_line(files, tmp_path):
    """A Ctrl-C whose KeyboardInterrupt never reaches CasADi, a stand-in for what CI once saw in the test above
    (the same leaked warnings and tracebacks; where the signal landed there is not known): the solve goes on,
    every later evaluation fails on the objective's record, and CasADi prints a warning and a traceback for
    each as IPOPT steps back. None of that echo reaches the user: the progress line, one line for the
    interrupt, exit 130, nothing written. Without the watch dropping an interrupted solve's output this test
    printed those tracebacks."""
    script = tmp_path / "lost.py"
    script.write_text(LOST_INTERRUPT)
    out = tmp_path / "id"
    proc = subprocess.run([sys.executable, str(script), "identify", "puma560", str(files["dir"] / "cmm.csv"),
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr
    progress, *rest = proc.stderr.splitlines()
    assert progress.startswith("identifying kinematic errors"), proc.stderr
    assert rest == ["invcal: interrupted; nothing written"], proc.stderr
    assert proc.stdout == "" and not out.exists()


# ---------------------------------------------------------------- 9. identify_linear on position-only data
def test_linear_method_on_positions_fits_them_without_nan():
    robot = puma560().with_hayati()
    tool = np.eye(4)
    tool[:3, 3] = [40.0, -70.0, 110.0]
    model = robot.with_frames(None, tool, tool_point=True)
    truth = model.with_errors(np.random.default_rng(1).normal(scale=[0.3, 0.3, 1e-3, 1e-3], size=(6, 4)))
    q = np.random.default_rng(2).uniform(robot.lower, robot.upper, (60, 6))
    T = truth.fk(q)
    T[:, :3, :3] = np.nan
    meas = Measurements(q, T, tuple(map(str, range(60))), "pos.csv", orientation=False)
    # all 24: from positions of a known point the last link's four errors move it in three directions only
    res = identify_linear(model, meas)
    assert not res.success and res.status == "singular normal matrix" and "dtheta6_rad" in res.message
    assert np.isfinite(res.delta).all()
    free = np.ones(24, bool)
    free[23] = False  # Δθ6
    res = identify_linear(model, meas, free=free)
    assert res.success and np.isfinite(res.delta).all()
    assert np.abs(res.residuals[:, :3]).max() < 1e-8  # exact data, exact model: the residual is rounding
    assert np.isnan(res.residuals[:, 3:]).all()  # orientation: not measured, not invented


# ---------------------------------------------------------------- 10. every refusal is an InputError
def test_library_refusals_are_input_errors(files):
    model = puma560().with_hayati()
    tracker = files["tracker"].measurements
    cases = [
        lambda: identify(model, tracker, frames=True, tool="frame"),
        lambda: identify(model, tracker, frames=True, tool="cube"),
        lambda: identify(model, tracker, frames=True, free=np.ones(3, bool)),
        lambda: identify(model, tracker, frames=True, method="newton"),
        lambda: identify(puma560().with_frames(None, None), Measurements(np.zeros((3, 5)), np.tile(np.eye(4), (3, 1, 1)),
                                                                         ("a", "b", "c")), frames=True),
    ]
    for case in cases:
        with pytest.raises(IdentificationInputError) as info:
            case()
        assert isinstance(info.value, InputError) and "\n" not in str(info.value)
