"""Identification: exactness on noise-free geometric data, solver agreement, failure reporting."""

import casadi as ca
import numpy as np
import pytest

from invcal import pose_error, puma560
from invcal.cli import main
from invcal.identify.identifiability import analyse, identifiability
from invcal.identify.identification import PoseWeights, identify, identify_linear
from invcal.measure.datasets import simulate_dataset
from invcal.measure.simulation import SimulationConfig, tracker_setup
from invcal.model.puma560 import TABLE2_ERRORS
from invcal.model.rotations import matrix_from_rotvec
from invcal.model.symbolic import pose_error as symbolic_pose_error


@pytest.fixture(scope="module")
def geometric():
    """Noise-free measurements of a truth with Table 2 errors only."""
    return simulate_dataset(11, SimulationConfig().geometric_only())


def split(data):
    ident = data.subsets.identification
    held = np.setdiff1d(np.arange(len(data.measurements)), ident)
    return data.measurements.subset(ident), data.measurements.subset(held)


@pytest.mark.parametrize("model_name", ["hayati", "dh_all_24"])
def test_noise_free_identification_is_exact(geometric, model_name):
    ident, held = split(geometric)
    nominal = puma560()
    if model_name == "hayati":
        res = identify(nominal.with_hayati(), ident)
    else:  # every D-H error free: singular at the nominal, regular at the truth
        res = identify(nominal, ident, free=np.ones(24, bool))
    assert res.success and res.status == "Solve_Succeeded"
    # residual on the identification poses: the truth lies in the model, so
    # only rounding remains (1e-6 mm asked; IPOPT tol 1e-10 gives far less)
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 1e-6
    assert np.linalg.norm(res.residuals[:, 3:], axis=1).max() < 1e-9
    # held-out joint values: the identified model reproduces the truth
    truth = geometric.robot.geometric
    e = pose_error(truth.fk(held.q), res.robot.fk(held.q))
    assert np.linalg.norm(e[:, :3], axis=1).max() < 1e-5


def dh_link(theta, d, a, alpha):
    """``Rz(θ) Tz(d) Tx(a) Rx(α)`` (mm, rad)."""
    ct, st, ca_, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca_, st * sa, a * ct], [st, ct * ca_, -ct * sa, a * st], [0, sa, ca_, d], [0, 0, 0, 1]])


#: What the frame convention holds at nominal for the Puma 560 with base and tool (frame or point).
HELD_AT_NOMINAL = ["dd1_mm", "dtheta1_rad", "da6_mm", "dd6_mm", "dalpha6_rad", "dtheta6_rad"]


def test_unknown_base_and_tool_are_identified_exactly():
    """Noise-free data, geometric truth plus a misregistered base and a misaligned tool."""
    config = SimulationConfig().geometric_only().replace(
        tool_rotvec_rad=(0.015, 0.02, 0.0), base_position_mm=(2.0, -1.5, 0.5), base_rotvec_rad=(8e-4, -6e-4, 3e-4))
    data = simulate_dataset(3, config)
    ident, held = split(data)
    model = puma560().with_hayati()
    dh_only = identify(model, ident)
    res = identify(model, ident, frames=True)
    assert res.success and res.frame_errors.shape == (12,)
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 1e-6
    e = pose_error(data.robot.measured_frame(held.q), res.robot.fk(held.q))
    assert np.linalg.norm(e[:, :3], axis=1).max() < 1e-5
    # what D-H alone cannot absorb: the tool's rotation about the flange y axis, the base's tilt
    assert np.degrees(np.linalg.norm(dh_only.residuals[:, 3:], axis=1)).mean() > 0.3
    # the redundancies are reported, not identified, by the convention: the base's z and yaw absorb Δd1 and
    # Δθ1, the tool frame the last link's four errors; those D-H errors are held at nominal
    dropped = [name for name, free in zip(model.error_names(True), res.free) if not free]
    assert dropped == HELD_AT_NOMINAL == res.extra["dropped"] == res.extra["redundant"]
    assert res.delta[0, 1] == res.delta[0, 3] == 0.0 and np.all(res.delta[5] == 0.0)
    combos = res.extra["unidentifiable"]
    assert len(combos) == 6
    assert any("dd1_mm" in c and "dbase_z_mm" in c for c in combos)
    assert any("dtheta1_rad" in c and "dbase_rz_rad" in c for c in combos)
    # so the identified base is the true one moved by the true Δd1 along and Δθ1 about z0 (the frame in which
    # the nominal first link is exact), and the tool is the true one seen from the nominal last link
    truth = TABLE2_ERRORS
    base = data.robot.instrument_frame() @ dh_link(truth[0, 3], truth[0, 1], 0.0, 0.0)
    nominal = puma560()
    link6 = [nominal.theta_offset[5], nominal.d[5], nominal.a[5], nominal.alpha[5]]
    true6 = dh_link(*(np.array(link6) + truth[5, [3, 1, 0, 2]]))
    tool = np.linalg.inv(dh_link(*link6)) @ true6 @ data.robot.tool()
    # exact data and model: the solver's tolerance (1e-10, scaled) leaves far less than 1e-6 mm and rad
    np.testing.assert_allclose(res.robot.base, base, atol=1e-6)
    np.testing.assert_allclose(res.robot.tool, tool, atol=1e-6)


def _frames_distance(A, B):
    """Position (mm) and rotation (rad) distance of two rigid transforms."""
    from invcal.model.rotations import rotvec_from_matrix

    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(np.linalg.norm(rotvec_from_matrix(A[:3, :3].T @ B[:3, :3])))


@pytest.mark.parametrize("instrument", ["cmm", "tracker"])
def test_frame_convention_does_not_depend_on_row_order_or_noise(instrument):
    """The same poses shuffled, and with noise: the same free set, and the same base and tool.

    Before the convention, QR's pivoting chose which of each redundant pair to keep from the row order, and
    the identified base jumped by the true Δd1 (0.244 mm) or Δθ1 (1 mrad) between runs. Shuffled, the
    answer is the same to the solver's tolerance (1e-6 mm / rad asked); with noise it moves by its
    standard error only: the CMM's (2 µm, 20 µrad) moves it by ~0.01 mm and 3e-5 rad, a tenth of the
    tracker's specification (1 µm + 0.6 µm/m) by ~3e-3 mm and 3e-5 rad: 0.05 mm and 0.1 mrad are far
    below a flip of the convention.
    """
    if instrument == "cmm":
        clean = SimulationConfig().geometric_only().replace(
            tool_rotvec_rad=(0.015, 0.02, 0.0), base_position_mm=(2.0, -1.5, 0.5), base_rotvec_rad=(8e-4, -6e-4, 3e-4))
        noisy = clean.replace(cmm_position_sigma_mm=0.002, cmm_orientation_sigma_rad=2e-5)
    else:
        clean = tracker_setup(np.random.default_rng(3)).geometric_only()
        noisy = clean.replace(tracker_sigma_mm=0.001, tracker_sigma_mm_per_m=0.0006)
    data = simulate_dataset(4, clean)
    ident = data.measurements.subset(data.subsets.identification)
    model = puma560().with_hayati()
    runs = [identify(model, ident, frames=True),
            identify(model, ident.subset(np.random.default_rng(0).permutation(len(ident))), frames=True)]
    noisy_data = simulate_dataset(4, noisy)
    runs.append(identify(model, noisy_data.measurements.subset(noisy_data.subsets.identification)
                         .subset(np.random.default_rng(1).permutation(len(ident))), frames=True))
    # a tool point's rotation is not a parameter at all; of the others, exactly the documented ones are held
    not_offered = ["dtool_rx_rad", "dtool_ry_rad", "dtool_rz_rad"] if instrument == "tracker" else []
    for res in runs:
        assert res.success and res.extra["dropped"] == HELD_AT_NOMINAL
        assert [n for n, f in zip(model.error_names(True), res.free) if not f] == HELD_AT_NOMINAL + not_offered
    for frame in ("base", "tool"):
        a, b, c = (getattr(r.robot, frame) for r in runs)
        assert max(_frames_distance(a, b)) < 1e-6
        position, rotation = _frames_distance(a, c)
        assert position < 0.05 and rotation < 1e-4, (frame, position, rotation)
    if instrument == "tracker":
        reference = runs[0]
        assert reference.robot.tool_point and reference.extra["no_effect"] == []


def test_bfgs_and_linear_agree_with_ipopt(geometric):
    ident, _ = split(geometric)
    model = puma560().with_hayati()
    ipopt = identify(model, ident)
    bfgs = identify(model, ident, method="bfgs", tol=1e-9)
    linear = identify_linear(model, ident)
    assert linear.success and linear.status == "converged"
    for other, tol in ((bfgs, 1e-4), (linear, 1e-8)):
        # BFGS stops on a gradient norm, so its poses agree less tightly
        assert np.abs(other.robot.fk(ident.q) - ipopt.robot.fk(ident.q)).max() < tol


def test_linear_method_fails_on_all_dh_errors_and_says_why(geometric):
    ident, _ = split(geometric)
    res = identify_linear(puma560(), ident)
    assert not res.success and res.status == "singular normal matrix"
    assert res.extra["rank"] == 23
    assert "dd2_mm" in res.message and "dd3_mm" in res.message
    np.testing.assert_array_equal(res.delta, 0.0)  # nothing half-done is returned as a result


def test_ipopt_failure_is_not_success(geometric):
    ident, _ = split(geometric)
    res = identify(puma560().with_hayati(), ident, max_iter=1)
    assert not res.success and res.status == "Maximum_Iterations_Exceeded"


def test_fixed_parameters_stay_fixed(geometric):
    ident, _ = split(geometric)
    free = np.ones(24, bool)
    free[[0, 5, 23]] = False
    res = identify(puma560().with_hayati(), ident, free=free)
    assert res.success
    assert np.all(res.delta.ravel()[~free] == 0.0)


def test_identifiability_indices_and_redundancy(geometric):
    q = geometric.measurements.q[geometric.subsets.identification]
    w = PoseWeights().diagonal()
    full = identifiability(puma560(), q, w)
    assert full.rank == 23 and full.condition_number == np.inf
    assert len(full.null_space) == 1 and "dd2_mm" in full.null_space[0] and "dd3_mm" in full.null_space[0]
    assert full.reduced.sum() == 23 and not full.reduced[[5, 9]].all()  # one of Δd2, Δd3 dropped
    hayati = identifiability(puma560().with_hayati(), q, w)
    assert hayati.rank == 24 and np.isfinite(hayati.condition_number) and hayati.condition_number < 100
    # the indices, against their definitions on a matrix with known singular values
    U, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(12, 3)))
    s = np.array([4.0, 2.0, 0.5])
    info = analyse(U * s, ["a", "b", "c"], configurations=2)  # analyse scales columns to unit length
    s_scaled = np.linalg.svd((U * s) / np.linalg.norm(U * s, axis=0), compute_uv=False)
    assert np.isclose(info.O1, np.prod(s_scaled) ** (1 / 3) / np.sqrt(2))
    assert np.isclose(info.O2, s_scaled[-1] / s_scaled[0])
    assert np.isclose(info.O3, s_scaled[-1])
    assert np.isclose(info.O4, s_scaled[-1] ** 2 / s_scaled[0])


def test_symbolic_pose_error_matches_numpy():
    Td, Ta = ca.SX.sym("Td", 4, 4), ca.SX.sym("Ta", 4, 4)
    f = ca.Function("e", [Td, Ta], [symbolic_pose_error(Td, Ta)])
    df = ca.Function("de", [Td, Ta], [ca.jacobian(symbolic_pose_error(Td, Ta), Ta)])
    rng = np.random.default_rng(5)
    for angle in (0.0, 1e-9, 1e-4, 0.1, 0.15, 1.0, 3.0):
        A = np.eye(4)
        A[:3, :3] = matrix_from_rotvec(rng.normal(size=3))
        A[:3, 3] = rng.normal(size=3) * 300
        axis = rng.normal(size=3)
        B = A.copy()
        B[:3, :3] = matrix_from_rotvec(axis / np.linalg.norm(axis) * angle) @ A[:3, :3]
        B[:3, 3] += 1.0
        # the series branch is truncated at u^4: 1e-12 relative below 8°
        assert np.abs(np.array(f(B, A)).ravel() - pose_error(B, A)).max() < 1e-12
        assert np.isfinite(np.array(df(B, A))).all()  # smooth, also at zero error


def test_identify_command(tmp_path, capsys):
    m = tmp_path / "m.csv"
    assert main(["simulate", "--out", str(m), "--seed", "2"]) == 0
    out = tmp_path / "id"
    assert main(["identify", "puma560", str(m), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["identified.toml", "parameters.csv", "report.md",
                                                     "residuals.csv", "summary.json"]
    from invcal import DHRobot

    robot = DHRobot.load(out / "identified.toml")
    assert robot.hayati[1] and not robot.hayati[[0, 2, 3, 4, 5]].any()
    assert robot.has_frames  # the base and tool frames are identified by default
    assert "Solve_Succeeded" in (out / "report.md").read_text()
    rows = (out / "parameters.csv").read_text().splitlines()
    assert rows[0] == "link,parameter,unit,nominal,error,identified,free,identifiable"
    assert len(rows) == 1 + 24 + 12 and rows[25].startswith("base,x,mm") and rows[-1].startswith("tool,rz,rad")
    assert len((out / "residuals.csv").read_text().splitlines()) == 289


def test_identify_command_failures_write_nothing_or_the_report_only(tmp_path, monkeypatch, capsys):
    m = tmp_path / "m.csv"
    assert main(["simulate", "--out", str(m), "--seed", "2"]) == 0
    lines = m.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:5] + [lines[3]]) + "\n")  # a duplicate row
    out = tmp_path / "id"
    assert main(["identify", "puma560", str(bad), "--out", str(out)]) == 2
    assert "duplicate" in capsys.readouterr().err and not out.exists()

    from invcal.identify import identification

    real = identification.identify
    monkeypatch.setattr(identification, "identify", lambda *a, **k: real(*a, **k, max_iter=1))
    assert main(["identify", "puma560", str(m), "--out", str(out)]) == 1
    # a failed solve writes its report only, which says why; never identified.toml
    assert "Maximum_Iterations_Exceeded" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "summary.json"]


def test_identify_command_on_another_robot(tmp_path):
    """Any robot file: a 6-joint arm with three parallel axes, measured noise-free."""
    from invcal import DHRobot
    from invcal.measure.measurements import Measurements, write_measurements

    nominal = DHRobot(
        a=[0.0, 400.0, 350.0, 0.0, 0.0, 0.0], d=[300.0, 0.0, 0.0, 120.0, 100.0, 80.0],
        alpha=[np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0],
        lower=[-3.0] * 6, upper=[3.0] * 6, name="parallel3",
    )
    assert list(nominal.parallel_links()) == [1, 2]  # axes 2, 3, 4 parallel
    truth = nominal.with_errors(np.random.default_rng(3).normal(scale=[0.5, 0.5, 2e-3, 2e-3], size=(6, 4)))
    q = np.random.default_rng(4).uniform(-2.5, 2.5, (80, 6))
    nominal.save(tmp_path / "robot.toml")
    write_measurements(tmp_path / "m.csv", Measurements(q, truth.fk(q), tuple(map(str, range(80)))))
    out = tmp_path / "id"
    assert main(["identify", str(tmp_path / "robot.toml"), str(tmp_path / "m.csv"), "--out", str(out)]) == 0
    identified = DHRobot.load(out / "identified.toml")
    assert list(np.flatnonzero(identified.hayati)) == [1, 2]
    q_new = np.random.default_rng(5).uniform(-2.5, 2.5, (50, 6))
    assert np.abs(identified.fk(q_new)[:, :3, 3] - truth.fk(q_new)[:, :3, 3]).max() < 1e-5
