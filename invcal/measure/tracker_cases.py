"""Simulated small-workspace laser-tracker data sets: the analogue of a user's report, for tests and benchmarks.

Every joint within ±17.5° of a centre pose, a reflector on a rod along the
flange axis (0.36 mm off it, 250 mm out), 150 poses, 7 µm noise, a tracker 2-3
m away at a random rotation, the nominal tool point a few mm off: the data on
which the exact-Hessian identification without a prior needed hundreds of
IPOPT iterations and let the tool point drift (the last link's parameters are
nearly redundant over so small a region). Four arms: the Puma 560, a KUKA
KR16-like 6R, an LBR iiwa-like and a YuMi-like 7R (standard D-H). Randomness
only through ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import numpy as np

from ..model.robot import DHRobot
from ..model.rotations import matrix_from_rotvec
from .measurements import Measurements
from .simulation import random_rotvec

#: The arms: (nominal robot, centre pose in deg, seed). The seeds (of the diagnosis'
#: stream, see :func:`small_workspace_tracker`) are ones where the old default struggles, like the user's two 7-joint arms
#: (214 and 785 iterations, the tool 38 mm off).
TRACKER_ARMS = {
    "puma560": ("puma560", (15.0, -40.0, 160.0, 20.0, 50.0, 10.0), 11),
    "kuka_like_6r": ("kuka", (10.0, -60.0, 80.0, 15.0, 45.0, -20.0), 21),
    "iiwa_like_7r": ("iiwa", (10.0, 35.0, -15.0, -70.0, 20.0, 50.0, 10.0), 12),
    "yumi_like_7r": ("yumi", (10.0, -40.0, 30.0, 30.0, 20.0, 40.0, 10.0), 12),
}


def tracker_arm(kind) -> DHRobot:
    """The nominal arm of ``TRACKER_ARMS`` (standard D-H, mm and rad)."""
    deg = np.pi / 180
    if kind == "puma560":
        from ..model.puma560 import puma560

        return puma560()
    if kind == "kuka":  # KUKA KR16-like, joints 2 and 3 parallel
        return DHRobot(a=[260.0, 680.0, 35.0, 0.0, 0.0, 0.0], d=[675.0, 0.0, 0.0, 670.0, 0.0, 115.0],
                              alpha=np.array([-90.0, 0.0, 90.0, -90.0, 90.0, 0.0]) * deg,
                              theta_offset=np.array([0.0, -90.0, 0.0, 0.0, 0.0, 0.0]) * deg,
                              lower=np.array([-185, -155, -130, -350, -130, -350]) * deg,
                              upper=np.array([185, 35, 154, 350, 130, 350]) * deg, name="kuka_like")
    if kind == "iiwa":  # KUKA LBR iiwa 14-like: a = 0, alternating twists
        return DHRobot(a=[0.0] * 7, d=[360.0, 0.0, 420.0, 0.0, 400.0, 0.0, 126.0],
                              alpha=np.array([-90.0, 90.0, 90.0, -90.0, -90.0, 90.0, 0.0]) * deg,
                              lower=np.array([-170, -120, -170, -120, -170, -120, -175]) * deg,
                              upper=np.array([170, 120, 170, 120, 170, 120, 175]) * deg, name="iiwa_like")
    # one arm of an ABB YuMi-like dual-arm robot: link offsets a != 0
    return DHRobot(a=[30.0, 30.0, 40.5, 40.5, 27.0, 27.0, 0.0], d=[166.0, 0.0, 251.5, 0.0, 265.0, 0.0, 36.0],
                          alpha=np.array([-90.0, 90.0, -90.0, -90.0, -90.0, 90.0, 0.0]) * deg,
                          lower=np.full(7, -168.0) * deg, upper=np.full(7, 168.0) * deg, name="yumi_like")


def small_workspace_tracker(kind, centre_deg, seed, M=150, M_hold=100, half_range_deg=17.5, sigma_mm=0.007,
                  reflector=(0.2, -0.3, 250.0), tool_error_mm=3.0):
    """A simulated small-workspace tracker data set: the nominal model as ``invcal identify`` prepares it
    (``.with_hayati()``, the nominal tool point a few mm off the true one), the measurements and held-out poses.

    The true robot: the nominal one with random D-H errors (lengths 0.1-1 mm, angles 0.01-0.1°, random signs),
    a base 2-3 m from the tracker at a uniformly random rotation, and the reflector at ``reflector`` in the
    flange frame. The random stream is the tracker diagnosis' (a random reflector is drawn and replaced), so
    a seed gives the same data set as there.
    """
    def rigid(p, R):
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, p
        return X

    rng = np.random.default_rng(seed)
    nominal = tracker_arm(kind)
    n = nominal.n
    err = np.zeros((n, 4))
    err[:, [0, 1]] = rng.uniform(0.1, 1.0, (n, 2)) * rng.choice([-1, 1], (n, 2))
    err[:, [2, 3]] = np.radians(rng.uniform(0.01, 0.1, (n, 2))) * rng.choice([-1, 1], (n, 2))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    B = rigid(direction * rng.uniform(2000.0, 3000.0), matrix_from_rotvec(random_rotvec(rng)))
    rng.normal(size=3)  # the diagnosis' random reflector, replaced by ``reflector``
    x = np.asarray(reflector, dtype=float)
    truth = nominal.with_errors(err).with_frames(B, rigid(x, np.eye(3)), tool_point=True)
    centre, h = np.radians(centre_deg), np.radians(half_range_deg)
    q = centre + rng.uniform(-h, h, (M, n))
    q_hold = centre + rng.uniform(-h, h, (M_hold, n))
    T = np.full((M, 4, 4), np.nan)
    T[:, 3] = [0.0, 0.0, 0.0, 1.0]
    T[:, :3, 3] = truth.fk(q)[:, :3, 3] + rng.normal(0.0, sigma_mm, (M, 3))
    meas = Measurements(q, T, tuple(str(i) for i in range(M)), f"sim-tracker-{kind}-{seed}", orientation=False)
    p_hold_true = truth.fk(q_hold)[:, :3, 3]
    p_hold_meas = p_hold_true + rng.normal(0.0, sigma_mm, p_hold_true.shape)
    x_nominal = x + rng.normal(size=3) / np.sqrt(3) * tool_error_mm
    model = nominal.with_hayati().with_frames(None, rigid(x_nominal, np.eye(3)), tool_point=True)
    return {"model": model, "meas": meas, "q_hold": q_hold, "p_hold_true": p_hold_true,
            "p_hold_meas": p_hold_meas, "tool_true": x}
