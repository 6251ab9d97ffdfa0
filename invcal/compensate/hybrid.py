"""Beyond the paper: a model-based correction plus a network for what the model leaves.

The identified model (here with base and tool frames) gives a correction by
itself (its inverse kinematics, or a Hopfield iteration); a pi-sigma network
is trained only on the difference between the measurement-based optimisation
targets and that model-based correction. The model carries the geometric
errors, which make most of the correction and whose shape (the ``1/sin q5``
coupling of the wrist, for one) is hard to learn from 144 poses; the network
learns the non-geometric remainder (gravity sag, transmission error), a far
smaller and smoother function.
"""

from __future__ import annotations

import numpy as np

from .base import CompensationResult, Compensator, check_inputs
from .pisigma import PiSigma


def model_joint_units(comp):
    """The ``joint_units`` of a model-based compensator's robot (``None`` when it has none)."""
    for attribute in ("model", "nominal", "identified"):
        robot = getattr(comp, attribute, None)
        if robot is not None:
            return tuple(robot.joint_units)
    return None


class Hybrid(Compensator):
    """Model-based correction + pi-sigma network on the residual.

    Parameters
    ----------
    model_compensator : Compensator
        E.g. :class:`invcal.compensate.optimisation.KinematicCalibration` on the
        identified model, or :class:`invcal.compensate.hopfield.Hopfield`.
    network : PiSigma, optional
        Untrained network (default ``PiSigma(hidden=2, training="lm", epochs=200, ridge=0.3)``: the
        residual is small and smooth, and few units with weight decay keep the network so between the
        calibration poses; see :data:`invcal.compensate.defaults.HYBRID_HIDDEN`).

    Attributes
    ----------
    network_ : PiSigma
        The trained network.
    """

    name = "hybrid"

    def __init__(self, model_compensator, network=None):
        self.model_compensator = model_compensator
        self.network = network

    def fit(self, T_desired, q0, dq_targets) -> Hybrid:
        """Train the network on ``dq_targets - model correction`` at the training poses.

        A training pose where the model-based correction fails has no residual to learn: it is left
        out, counted in ``dropped_training_`` and warned about; fewer than 10 poses left is an error.
        The joint units (prismatic joints in mm) are those of the model compensator's robot.
        """
        base = self.model_compensator.compensate(T_desired, q0)
        ok = np.asarray(base.success)
        self.dropped_training_ = int((~ok).sum())
        if ok.sum() < 10:
            raise ValueError(f"the model-based correction failed at training poses: {base.counts()}")
        if self.dropped_training_:
            import warnings

            warnings.warn(f"hybrid: {self.dropped_training_} training poses left out, where the model-based "
                          f"correction failed ({base.counts()})", stacklevel=2)
        net = self.network if self.network is not None else PiSigma(hidden=2, training="lm", epochs=200, ridge=0.3)
        self.network_ = net.fit(np.asarray(q0)[ok], (np.asarray(dq_targets) - base.dq)[ok],
                                joint_units=model_joint_units(self.model_compensator))
        return self

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.network_.input_mean_.size)
        base = self.model_compensator.compensate(T_desired, q0)
        dq = base.dq + self.network_.predict(q0)
        status = np.where(base.success, "ok", base.status)
        return CompensationResult.build(self.name, q0, dq, status, base.iterations)
