"""Accuracy of compensated joints measured on the robot: per-row errors and ISO 9283 pose figures.

The functions behind ``invcal evaluate``; they take tables and return rows.
"""

from __future__ import annotations

import numpy as np

from ..compensate.workflow import WorkflowError, check_distinct_ids
from ..model.pose import orientation_error_deg, position_error_mm
from ..model.rotations import (
    matrix_from_quaternion,
    quaternion_from_matrix,
    rotation_angle,
)


def iso9283(T_commanded, T_attained, orientation=True):
    """ISO 9283 pose accuracy and repeatability of one pose measured ``m`` times.

    Parameters
    ----------
    T_commanded : (4, 4)
        The desired (commanded) pose.
    T_attained : (m, 4, 4)
        The attained poses, measured.

    Returns
    -------
    dict
        ``AP_mm``: distance from the commanded position to the barycentre of
        the attained ones; ``RP_mm = mean(l) + 3 S_l`` with ``l`` the
        distances of the attained positions from their barycentre (``S_l``
        the sample SD, ``nan`` for one measurement); ``AP_deg``: angle from
        the commanded orientation to the mean attained one (quaternion
        average); ``RP_deg``: the same statistic as ``RP_mm`` for the angles
        from the mean orientation. Without ``orientation`` (position-only
        measurements) the two angle figures are left out.
    """
    p = T_attained[:, :3, 3]
    bary = p.mean(axis=0)
    l = np.linalg.norm(p - bary, axis=1)
    m = len(p)
    if not orientation:
        return {"measurements": m, "AP_mm": float(np.linalg.norm(bary - T_commanded[:3, 3])),
                "RP_mm": float(l.mean() + 3 * l.std(ddof=1)) if m > 1 else float("nan")}
    quat = quaternion_from_matrix(T_attained[:, :3, :3])
    quat = np.where((quat @ quat[0])[:, None] < 0, -quat, quat)
    mean_q = quat.mean(axis=0)
    R_mean = matrix_from_quaternion(mean_q / np.linalg.norm(mean_q))
    a = np.degrees(rotation_angle(T_attained[:, :3, :3] @ R_mean.T))
    m = len(p)
    return {"measurements": m, "AP_mm": float(np.linalg.norm(bary - T_commanded[:3, 3])),
            "RP_mm": float(l.mean() + 3 * l.std(ddof=1)) if m > 1 else float("nan"),
            "AP_deg": float(np.degrees(rotation_angle(R_mean @ T_commanded[:3, :3].T))),
            "RP_deg": float(a.mean() + 3 * a.std(ddof=1)) if m > 1 else float("nan")}


def matched_targets(targets, meas) -> np.ndarray:
    """``(M,)`` index of each measured row's target, matched by ``point_id`` (distinct in the targets)."""
    check_distinct_ids(targets, required=True)
    index = {pid: k for k, pid in enumerate(targets.point_id)}
    for k, pid in enumerate(meas.point_id):
        if pid not in index:
            raise WorkflowError(f"{meas.source}, row {k + 1} (line {k + 2}), column point_id: {pid!r} is not a "
                                f"point_id of {targets.path}")
    return np.array([index[pid] for pid in meas.point_id], dtype=int)


def evaluate_measurements(targets, meas, T_targets=None):
    """Per-row errors and per-pose ISO 9283 figures of measurements against their targets.

    Rows are matched by ``point_id`` (:func:`matched_targets`). ``T_targets``
    ``(K, 4, 4)``: the targets in the measurements' frame (default
    ``targets.T``, see :func:`invcal.compensate.workflow.to_instrument`).
    Position-only measurements give position figures only.
    """
    T_targets = targets.T if T_targets is None else T_targets
    idx = matched_targets(targets, meas)
    Td = T_targets[idx]
    position = position_error_mm(Td, meas.T)
    orientation = orientation_error_deg(Td, meas.T) if meas.orientation else None
    rows = []
    for k, pid in enumerate(meas.point_id):
        row = {"point_id": pid, "position_error_mm": float(position[k])}
        if orientation is not None:
            row["orientation_error_deg"] = float(orientation[k])
        rows.append(row)
    per_pose = []
    for j in dict.fromkeys(idx):  # each measured target once, in the order first measured
        sel = idx == j
        stats = iso9283(T_targets[j], meas.T[sel], meas.orientation)
        per_pose.append({"point_id": targets.point_id[j], **stats})
    return rows, per_pose
