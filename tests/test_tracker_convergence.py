"""Small-workspace laser-tracker identification converges with ``invcal identify``'s defaults.

The set-up (a user's report, two 7-joint arms needing 214 and 785 IPOPT
iterations, the tool point 38 mm off): every joint within ±17.5° of a centre
pose, 150 positions with 7 µm isotropic noise, 100 held-out poses from the
same region; the reflector 0.36 mm off the flange axis, 250 mm out
(``[0.2, -0.3, 250]`` mm), the nominal tool point ~3 mm off the true one; the
tracker 2-3 m from the base at a random rotation; random D-H errors (lengths
0.1-1 mm, angles 0.01-0.1°). The model is ``.with_hayati()``, as the CLI
prepares it. Two arms: a KUKA-like 6R (seed 21) and an iiwa-like 7R (seed
12), the same data sets as the tracker diagnosis and ``benchmarks/run.py``'s
``tracker_convergence`` task (``_case`` below draws the same random stream).

With the reflector near the last joint axis, link n-1's errors are nearly
redundant over so small a region (condition number 1e5-5e5): the exact
Hessian is indefinite along them, and the unregularised minimum itself lies
far away (noise-driven). The fix is IPOPT with the Gauss-Newton Hessian and a
weak prior on the kinematic errors, noise estimated from the fit (the CLI's
defaults, taken here from its own parser and ``prior_choice``).

Tolerances:

* ``<= 50`` IPOPT iterations over all solves (the empirical-Bayes noise
  and prior-scale iteration runs a few solves here): the defaults need 11 and 28; the old path
  hundreds to thousands. An iteration count, not a time, so load-free.
* held-out RMS against the noise-free truth at most 1.25x the unregularised
  fit's: the prior must not cost accuracy where the data do speak (both reach
  ~3 µm, below the 7 µm noise; 25 % leaves room for the prior's own small
  bias, not for a prior that overrides the data).
* tool point within 2 mm of the truth: the D-H errors of the last link that
  the convention holds at nominal (its d and a, up to 1 mm each here) go into
  the tool point, so ~1 mm is the exact answer; the unregularised minimum
  puts it 6 mm (iiwa) and 30 mm (KUKA) away.
* the mechanism (a regression guard for the diagnosis on these two seeds, not
  a claim about every seed): the old path (exact Hessian, no prior) does not
  finish in 50 iterations (capped at 60 to keep the file fast; uncapped it
  takes 790 iterations on the iiwa and runs to the 3000-iteration limit on the
  KUKA), and the unregularised minimum drifts the tool by more than 5 mm.
"""

import numpy as np
import pytest

import invcal
from invcal.cli import build_parser
from invcal.cli.identify import identify_options
from invcal.identify.identification import PoseWeights, identify
from invcal.measure.measurements import Measurements
from invcal.measure.simulation import random_rotvec
from invcal.model.rotations import matrix_from_rotvec

DEG = np.pi / 180
REFLECTOR = (0.2, -0.3, 250.0)


def _kuka_like():
    return invcal.DHRobot(a=[260.0, 680.0, 35.0, 0.0, 0.0, 0.0], d=[675.0, 0.0, 0.0, 670.0, 0.0, 115.0],
                          alpha=np.array([-90.0, 0.0, 90.0, -90.0, 90.0, 0.0]) * DEG,
                          theta_offset=np.array([0.0, -90.0, 0.0, 0.0, 0.0, 0.0]) * DEG,
                          lower=np.array([-185, -155, -130, -350, -130, -350]) * DEG,
                          upper=np.array([185, 35, 154, 350, 130, 350]) * DEG, name="kuka_like")


def _iiwa_like():
    return invcal.DHRobot(a=[0.0] * 7, d=[360.0, 0.0, 420.0, 0.0, 400.0, 0.0, 126.0],
                          alpha=np.array([-90.0, 90.0, 90.0, -90.0, -90.0, 90.0, 0.0]) * DEG,
                          lower=np.array([-170, -120, -170, -120, -170, -120, -175]) * DEG,
                          upper=np.array([170, 120, 170, 120, 170, 120, 175]) * DEG, name="iiwa_like")


ARMS = {  # name: (nominal, centre pose in deg, seed)
    "kuka_like_6r": (_kuka_like, (10.0, -60.0, 80.0, 15.0, 45.0, -20.0), 21),
    "iiwa_like_7r": (_iiwa_like, (10.0, 35.0, -15.0, -70.0, 20.0, 50.0, 10.0), 12),
}


def _rigid(p, R=None):
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = np.eye(3) if R is None else R, p
    return X


def _case(nominal, centre_deg, seed, M=150, M_hold=100, half_range_deg=17.5, sigma_mm=0.007):
    rng = np.random.default_rng(seed)
    nominal = nominal()
    n = nominal.n
    err = np.zeros((n, 4))
    err[:, [0, 1]] = rng.uniform(0.1, 1.0, (n, 2)) * rng.choice([-1, 1], (n, 2))
    err[:, [2, 3]] = np.radians(rng.uniform(0.01, 0.1, (n, 2))) * rng.choice([-1, 1], (n, 2))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    base = _rigid(direction * rng.uniform(2000.0, 3000.0), matrix_from_rotvec(random_rotvec(rng)))
    rng.normal(size=3)  # the diagnosis' random reflector, replaced by REFLECTOR (keeps its random stream)
    x = np.array(REFLECTOR)
    truth = nominal.with_errors(err).with_frames(base, _rigid(x), tool_point=True)
    centre, h = np.radians(centre_deg), np.radians(half_range_deg)
    q = centre + rng.uniform(-h, h, (M, n))
    q_hold = centre + rng.uniform(-h, h, (M_hold, n))
    T = np.full((M, 4, 4), np.nan)
    T[:, 3] = [0.0, 0.0, 0.0, 1.0]
    T[:, :3, 3] = truth.fk(q)[:, :3, 3] + rng.normal(0.0, sigma_mm, (M, 3))
    meas = Measurements(q, T, tuple(str(i) for i in range(M)), f"sim-tracker-{seed}", orientation=False)
    p_hold = truth.fk(q_hold)[:, :3, 3]
    rng.normal(0.0, sigma_mm, p_hold.shape)  # the held-out measurement noise (unused: scored on the truth)
    x_nominal = x + rng.normal(size=3) / np.sqrt(3) * 3.0
    model = nominal.with_hayati().with_frames(None, _rigid(x_nominal), tool_point=True)
    return model, meas, q_hold, p_hold, x


def _cli_defaults(model, meas):
    """``invcal identify ROBOT FILE --out DIR``'s call, with the options its parser defaults to."""
    cli = build_parser().parse_args(["identify", "robot.toml", "tracker.csv", "--out", "identified"])
    return identify(model, meas, PoseWeights(cli.balance), **identify_options(cli, model, meas, not cli.no_frames))


def _scores(result, q_hold, p_hold, tool_true):
    """(held-out RMS against the noise-free truth in mm, tool point's distance from the truth in mm)."""
    e = result.robot.fk(q_hold)[:, :3, 3] - p_hold
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), float(np.linalg.norm(result.robot.tool[:3, 3] - tool_true))


@pytest.fixture(scope="module", params=list(ARMS))
def arm(request):
    """The case, and its unregularised minimum (Gauss-Newton, no prior: the old path's minimum, reached fast)."""
    model, meas, q_hold, p_hold, tool_true = _case(*ARMS[request.param])
    ml = identify(model, meas, frames=True, hessian="gauss-newton")
    assert ml.status == "Solve_Succeeded", ml.status
    return {"name": request.param, "model": model, "meas": meas, "q_hold": q_hold, "p_hold": p_hold,
            "tool_true": tool_true, "ml": ml}


def test_cli_defaults_converge_fast_and_keep_the_tool(arm):
    res = _cli_defaults(arm["model"], arm["meas"])
    assert res.status == "Solve_Succeeded" and res.success, res.status
    assert res.iterations <= 50, (arm["name"], res.iterations, res.extra.get("rounds"))
    rms, tool = _scores(res, arm["q_hold"], arm["p_hold"], arm["tool_true"])
    rms_ml, _ = _scores(arm["ml"], arm["q_hold"], arm["p_hold"], arm["tool_true"])
    assert rms <= 1.25 * rms_ml, (arm["name"], rms, rms_ml)  # the prior must not cost accuracy
    assert tool < 2.0, (arm["name"], tool)


def test_old_path_struggles_on_these_seeds(arm):
    """The diagnosis' mechanism, on these two seeds: the exact Hessian without a prior does not finish in 50
    iterations (capped at 60 here), and the unregularised minimum carries the tool point more than 5 mm off."""
    old = identify(arm["model"], arm["meas"], frames=True, max_iter=60)
    _, old_tool = _scores(old, arm["q_hold"], arm["p_hold"], arm["tool_true"])
    assert old.iterations > 50 or old.status != "Solve_Succeeded" or old_tool > 5.0, \
        (arm["name"], old.iterations, old.status, old_tool)
    _, ml_tool = _scores(arm["ml"], arm["q_hold"], arm["p_hold"], arm["tool_true"])
    assert ml_tool > 5.0, (arm["name"], ml_tool)
