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
  and prior-scale iteration runs a few solves here): the defaults need 23 and 30 (benchmark row
  ``tracker_convergence``); the old path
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

from invcal.cli import build_parser
from invcal.cli.identify import identify_options
from invcal.identify.identification import PoseWeights, identify
from invcal.measure.tracker_cases import TRACKER_ARMS, small_workspace_tracker

ARMS = ("kuka_like_6r", "iiwa_like_7r")  # the worst of the diagnosis' sweep


def _case(name):
    """``(model, measurements, held-out joints, their true positions, the true tool point)`` of an arm."""
    case = small_workspace_tracker(*TRACKER_ARMS[name])
    return case["model"], case["meas"], case["q_hold"], case["p_hold_true"], case["tool_true"]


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
    model, meas, q_hold, p_hold, tool_true = _case(request.param)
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
