"""Calibrating your own robot: fit a compensator, compensate targets.

The functions behind ``invcal fit`` and ``invcal compensate`` (``invcal
evaluate`` is :mod:`invcal.evaluate.iso9283`); they take robots and tables and return tables, so they
serve scripts as well as the command line.

Conventions. A measurement row pairs the joint values the controller
commanded (its nominal inverse kinematics of a desired pose) with the pose
measured there; the desired pose of that row is therefore the nominal
model's pose at those joint values. The measurement-based optimisation
(:mod:`invcal.compensate.optimisation`) of each row gives the corrections the networks
learn.

Robots: a :class:`~invcal.DHRobot` or any :class:`~invcal.model.chain.SerialChain`
(with the same number of joints for the nominal and the identified model).
A prismatic joint's values and corrections are in mm, in ``qK_mm`` /
``qK_nominal_mm`` / ``dqK_mm`` columns; the networks encode it as a length
(:mod:`invcal.compensate.pisigma`), and a fitted compensator records the
joint units it was fitted for (``joint_units``), checked on loading.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import atomic_write_text, read_user_text
from ..identify.identification import PoseWeights
from ..model.pose import pose_error
from .defaults import HYBRID_HIDDEN, HYBRID_RIDGE, RIDGE
from .hopfield import Hopfield
from .hybrid import Hybrid
from .newton import NewtonRaphson
from .optimisation import BatchedOptimisation, KinematicCalibration
from .pisigma import PiSigma

METHODS = ("newton", "optimisation", "hopfield", "pisigma", "hybrid", "kinematic")
LEARNING = ("pisigma", "hybrid")
COMPENSATOR_FORMAT = "invcal.compensator/1"


class WorkflowError(InputError):
    """Inputs that do not fit together; the message names the file."""


def file_digest(path) -> str:
    """SHA-256 of a file's bytes (ties a fitted compensator to its identified model)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def training_targets(nominal, identified, meas, weights=PoseWeights()):
    """Desired poses, nominal joints and the optimisation corrections of measured rows.

    Needs measured orientations (the targets are full poses).

    Returns
    -------
    T_desired : (M, 4, 4), q0 : (M, n), dq : (M, n), ok : (M,) bool
        ``ok`` is false where the optimisation did not converge (those rows
        must not be learnt).
    """
    meas.require_orientation("fitting a compensator (its training targets are the measurement-based optimisation "
                             "corrections of full poses)")
    T_desired = nominal.fk(meas.q)
    if identified.has_frames and not nominal.has_frames:  # the desired poses in the instrument's coordinates
        T_desired = identified.base @ T_desired @ identified.tool
    res = BatchedOptimisation(identified, weights).compensate(T_desired, meas.q, meas.T)
    return T_desired, meas.q, res.dq, res.success


def fit_compensator(method, nominal, identified, identified_path, meas, training="lm", epochs=None, seed=0,
                    ridge=None):
    """Fit ``pisigma`` or ``hybrid`` on measurements; returns the JSON-ready document to save.

    The document (format ``invcal.compensator/1``) holds the method, the
    SHA-256 of the identified robot file it was fitted with, the number of
    rows used and the network (:meth:`invcal.compensate.pisigma.PiSigma.to_dict`).
    """
    if method not in LEARNING:
        raise WorkflowError(f"method {method!r} learns nothing; only {', '.join(LEARNING)} are fitted")
    T_desired, q0, dq, ok = training_targets(nominal, identified, meas)
    if ok.sum() < 10:
        raise WorkflowError(f"{meas.source}: only {int(ok.sum())} rows give optimisation targets; 10 or more needed")
    epochs = epochs if epochs is not None else (200 if training == "lm" else 5000)
    # the hybrid's remainder needs fewer units and more decay (see invcal.compensate.defaults)
    hidden = HYBRID_HIDDEN if method == "hybrid" else 6
    if ridge is None:
        ridge = HYBRID_RIDGE if method == "hybrid" else RIDGE
    net = PiSigma(hidden=hidden, training=training, epochs=epochs, seed=seed, ridge=ridge if training == "lm" else 0.0)
    if method == "pisigma":
        net.fit(q0[ok], dq[ok], joint_units=nominal.joint_units)
    else:
        net = Hybrid(KinematicCalibration(identified), net).fit(T_desired[ok], q0[ok], dq[ok]).network_
    return {"format": COMPENSATOR_FORMAT, "method": method, "identified_sha256": file_digest(identified_path),
            "joints": int(nominal.n), "joint_units": list(nominal.joint_units),
            "rows_used": int(ok.sum()), "rows_dropped": int((~ok).sum()),
            "base_model": "kinematic" if method == "hybrid" else None,
            "network": net.to_dict()}


def save_compensator(document, path) -> None:
    atomic_write_text(path, json.dumps(document, indent=1) + "\n")


def load_compensator(path, method, identified_path, n, joint_units=None):
    """Read a fitted compensator and check it belongs to ``method``, the identified model and (given) the joint
    units of the robot (``"rad"`` / ``"mm"`` per joint; default all rad)."""
    path = Path(path)
    try:
        doc = json.loads(read_user_text(path, "compensator file", WorkflowError))
    except json.JSONDecodeError as exc:
        raise WorkflowError(f"{path}: not a compensator file (invalid JSON: {exc.msg}, line {exc.lineno})") from None
    if not isinstance(doc, dict) or doc.get("format") != COMPENSATOR_FORMAT:
        raise WorkflowError(f"{path}: not an invcal compensator file (key 'format' is not {COMPENSATOR_FORMAT!r})")
    if doc.get("method") != method:
        raise WorkflowError(f"{path}: key 'method': fitted for {doc.get('method')!r}, not {method!r}")
    if doc.get("joints") != n:
        raise WorkflowError(f"{path}: key 'joints': fitted for {doc.get('joints')} joints, the robot has {n}")
    if doc.get("identified_sha256") != file_digest(identified_path):
        raise WorkflowError(f"{path}: key 'identified_sha256': fitted with another identified model than "
                            f"{identified_path}")
    if "network" not in doc:
        raise WorkflowError(f"{path}: key 'network': missing")
    try:
        net = PiSigma.from_dict(doc["network"])
    except ValueError as exc:
        raise WorkflowError(f"{path}: key 'network': {exc}") from None
    if net.input_mean_.size != n:
        raise WorkflowError(f"{path}: key 'network': {net.input_mean_.size} inputs, the robot has {n} joints")
    if net.weights_.shape[0] != n:
        raise WorkflowError(f"{path}: key 'network': {net.weights_.shape[0]} outputs, the robot has {n} joints")
    units = tuple(joint_units) if joint_units is not None else ("rad",) * n
    fitted = doc.get("joint_units", list(net.input_units_))
    if not isinstance(fitted, list) or not all(isinstance(u, str) for u in fitted):
        raise WorkflowError(f"{path}: key 'joint_units': a list of 'rad' / 'mm' per joint expected, got {fitted!r}")
    for key, have in (("joint_units", tuple(fitted)), ("network.input_units", net.input_units_)):
        if tuple(have) != units:
            j = next((k for k in range(min(len(have), n)) if have[k] != units[k]), 0)
            raise WorkflowError(f"{path}: key '{key}': fitted for joint units {', '.join(map(str, have))}, but "
                                f"joint {j + 1} of the robot is in {units[j]} ({'prismatic' if units[j] == 'mm' else 'revolute'})")
    return net


def compensator(method, nominal, identified, network=None, balance=500.0, lam=0.0, iterations=None):
    """The compensator of a method name (the ``--method`` of ``invcal compensate``).

    Targets are poses of the identified model's end frame in its world (the
    instrument's coordinates when it has a base frame). Newton-Raphson and
    the Hopfield network take their Jacobian from the nominal model; when
    the identified model carries base and tool frames the nominal chain gets
    the same frames, so that Jacobian and pose errors refer to one frame.
    """
    weights = PoseWeights(balance)
    if identified.has_frames and not nominal.has_frames:
        nominal = nominal.with_frames(identified.base, identified.tool)
    if method == "newton":
        return NewtonRaphson(nominal, identified, iterations=iterations or 2, balance_mm_per_rad=balance)
    if method == "optimisation":
        return BatchedOptimisation(identified, weights)
    if method == "kinematic":
        return KinematicCalibration(identified, weights)
    if method == "hopfield":
        return Hopfield(nominal, identified, Q=weights.diagonal(), Lam=lam, iterations=iterations or 1)
    if method == "pisigma":
        return network
    if method == "hybrid":
        hybrid = Hybrid(KinematicCalibration(identified, weights))
        hybrid.network_ = network
        return hybrid
    raise WorkflowError(f"unknown method {method!r} (one of {', '.join(METHODS)})")


@dataclass
class Compensated:
    """Output rows of ``invcal compensate``."""

    T_desired: np.ndarray
    q_nominal: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    predicted: np.ndarray  #: (N, 6) pose error the identified model predicts at q (mm, rad)
    status: np.ndarray
    point_id: tuple
    joint_units: tuple = ()  #: "rad" or "mm" per joint (the unit of q, q_nominal and dq's columns); () = all rad


def compensate_targets(comp, identified, T_desired, q_nominal, point_id, valid=None,
                       balance_mm_per_rad=500.0) -> Compensated:
    """Compensate desired poses; rows without nominal joints (``valid`` false) are reported, not compensated.

    A row whose correction the identified model predicts to miss the target
    by more than the nominal joints do (weighted pose error, ``L`` =
    ``balance_mm_per_rad``; position only for a tool point) is not
    compensated either: status ``"not_improved"``, nominal joints kept. A
    fixed procedure (Newton-Raphson, Hopfield, a network) far from where it
    holds would otherwise be reported ``"ok"``.
    """
    N, n = q_nominal.shape
    valid = np.ones(N, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    q = np.array(q_nominal, dtype=float)
    dq = np.full((N, n), np.nan)
    status = np.full(N, "no_nominal_solution", dtype="<U40")
    predicted = np.full((N, 6), np.nan)
    if valid.any():
        res = comp.compensate(T_desired[valid], q_nominal[valid])
        q[valid], dq[valid], status[valid] = res.q, res.dq, res.status
        L = 0.0 if identified.tool_point else float(balance_mm_per_rad)

        def score(e):
            return np.sqrt(np.sum(e[:, :3] ** 2, axis=1) + L**2 * np.sum(e[:, 3:] ** 2, axis=1))

        after = pose_error(T_desired[valid], identified.fk(q[valid]))
        before = pose_error(T_desired[valid], identified.fk(q_nominal[valid]))
        worse = np.isin(status[valid], ("ok", "converged")) & (score(after) > score(before))
        idx = np.flatnonzero(valid)[worse]
        status[idx] = "not_improved"
        q[idx] = q_nominal[idx]
        after[worse] = before[worse]
        predicted[valid] = after
        dq[valid & ~np.isin(status, ("ok", "converged"))] = np.nan
    return Compensated(T_desired, q_nominal, q, dq, predicted, status, tuple(point_id),
                       tuple(getattr(identified, "joint_units", ())))


def _known(v):
    return float(v) if np.isfinite(v) else ""


def compensated_rows(c: Compensated):
    from ..model.rotations import quaternion_from_matrix

    quat = quaternion_from_matrix(c.T_desired[:, :3, :3])
    rows = []
    for k in range(c.q.shape[0]):
        row = {"point_id": c.point_id[k] or str(k + 1)}
        row.update({name: float(v) for name, v in zip(("x_mm", "y_mm", "z_mm"), c.T_desired[k, :3, 3])})
        row.update({name: float(v) for name, v in zip(("qw", "qx", "qy", "qz"), quat[k])})
        n = c.q.shape[1]
        units = tuple(c.joint_units) or ("rad",) * n
        # a value that is not known (no nominal solution, a failed correction) is left empty, never "nan"
        row.update({f"q{j + 1}_nominal_{units[j]}": _known(c.q_nominal[k, j]) for j in range(n)})
        row.update({f"q{j + 1}_{units[j]}": _known(c.q[k, j]) for j in range(n)})
        row.update({f"dq{j + 1}_{units[j]}": _known(c.dq[k, j]) for j in range(n)})
        row["predicted_position_mm"] = _known(np.linalg.norm(c.predicted[k, :3]))
        ori = float(np.degrees(np.linalg.norm(c.predicted[k, 3:])))
        row["predicted_orientation_deg"] = ori if np.isfinite(ori) else ""  # empty: not known (a tool point)
        row["status"] = str(c.status[k])
        rows.append(row)
    return rows


def check_distinct_ids(table, required=False) -> None:
    """Refuse a target table whose ``point_id``s repeat (or, ``required``, are missing), naming the row.

    Measurements are matched to targets by ``point_id`` (``invcal evaluate``), so two targets of one id
    would be confused.
    """
    seen = {}
    for k, pid in enumerate(table.point_id):
        if not pid:
            if required:
                raise WorkflowError(f"{table.path}, row {k + 1} (line {k + 2}), column point_id: empty; every target "
                                    "needs its own point_id")
            continue
        if pid in seen:
            raise WorkflowError(f"{table.path}, row {k + 1} (line {k + 2}), column point_id: {pid!r} repeats row "
                                f"{seen[pid] + 1}; every target needs its own point_id")
        seen[pid] = k


def to_instrument(T, frame, identified=None):
    """Poses ``T`` ``(..., 4, 4)`` given in ``frame`` ("base" or "instrument") in instrument coordinates.

    The robot base frame is the identified model's ``[base]`` (``B``:
    ``T_instrument = B @ T_base``); without an identified base the two
    frames are one.
    """
    if frame not in ("base", "instrument"):
        raise WorkflowError(f"frame must be 'base' or 'instrument', got {frame!r}")
    if frame == "instrument" or identified is None or not identified.has_frames:
        return np.asarray(T, dtype=float)
    return identified.base @ np.asarray(T, dtype=float)
