"""Accuracy of joint values on a true (simulated) robot: the figure every study reports."""

from __future__ import annotations

from ..model.pose import orientation_error_deg, position_error_mm


def evaluate(truth, T_desired, q):
    """Pose errors reached on a true robot: position (mm) and orientation (deg) per point.

    Parameters
    ----------
    truth : callable
        ``truth(q) -> (..., 4, 4)``, e.g. :meth:`invcal.measure.simulation.SimulatedRobot.measured_frame`
        (never a model).
    T_desired : (..., 4, 4)
    q : (..., n)
        Commanded joint values.

    Returns
    -------
    position_mm, orientation_deg : ndarray, shape (...)
    """
    T = truth(q)
    return position_error_mm(T_desired, T), orientation_error_deg(T_desired, T)
