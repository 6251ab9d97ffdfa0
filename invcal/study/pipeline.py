"""The paper's whole calibration, run once per seed and shared by the studies.

``run(seed)`` simulates the measurement campaign, identifies the robot the
paper's way and ours, computes the optimisation targets of the training
poses, trains the networks and builds every compensator of Table 3. The
result is cached in memory per ``(seed, quick)``, so ``invcal reproduce``
runs it once for all studies.

Which identified model each method uses:

* the paper's methods (kinematic calibration, Newton-Raphson, Hopfield) use
  the paper's identification: the 24 D-H errors (Hayati's β for the parallel
  joints 2 and 3), ``Q = I`` with mm and rad;
* the optimisation compensation, whose targets train the networks, and the
  hybrid use ours: the D-H errors plus the base and tool frames, with the
  balanced ``Q`` (:class:`invcal.identify.identification.PoseWeights`).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from ..compensate.defaults import HYBRID_HIDDEN, HYBRID_RIDGE, RIDGE  # noqa: F401 (the studies' defaults)
from ..compensate.hopfield import Hopfield
from ..compensate.hybrid import Hybrid
from ..compensate.newton import NewtonRaphson
from ..compensate.optimisation import BatchedOptimisation, KinematicCalibration
from ..compensate.pisigma import PiSigma
from ..compensate.polynomial import PolynomialCompensator
from ..evaluate.accuracy import evaluate
from ..identify.identification import (
    PAPER_WEIGHTS,
    IdentificationResult,
    PoseWeights,
    identify,
)
from ..measure.datasets import Dataset, simulate_dataset
from ..model.puma560 import puma560

#: The paper's Hopfield settings (section 4.2): Q = I, Λ = 0, μ_i = 1e6, dq(0) = 0.
PAPER_HOPFIELD = {"Q": (1.0,) * 6, "Lam": 0.0, "mu": 1e6}
#: LMS epochs of Fig. 4 and the stronger training's LM iterations.
LMS_EPOCHS, LM_ITERATIONS = 5000, 200


@dataclass
class Calibration:
    """Everything the studies need from one calibration run."""

    data: Dataset
    ident_paper: IdentificationResult
    ident_ours: IdentificationResult
    train_targets: np.ndarray  #: (144, 6) optimisation corrections of the training poses (rad)
    compensators: dict
    fit_seconds: dict = field(default_factory=dict)
    training: np.ndarray = None  #: the training poses used (indices into the data set)
    dropped_training: int = 0  #: training poses left out because their optimisation did not converge

    def truth(self, q):
        """Poses the instrument sees on the simulated true robot (noise-free)."""
        return self.data.robot.measured_frame(q)

    def compensate(self, name, index):
        """Compensation of the poses ``index`` (into the data set) by one method."""
        comp = self.compensators[name]
        T, q0 = self.data.desired[index], self.data.q_nominal[index]
        if name == "before":
            from ..compensate.base import CompensationResult

            return CompensationResult.build("before", q0, np.zeros_like(q0), np.full(len(q0), "ok"), 0)
        if name == "optimisation":
            return comp.compensate(T, q0, self.data.measurements.T[index])
        return comp.compensate(T, q0)

    def errors(self, name, index):
        """Position (mm) and orientation (deg) errors reached on the true robot."""
        res = self.compensate(name, index)
        return evaluate(self.truth, self.data.desired[index], res.q)


METHODS = ("before", "kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "pisigma_ridge", "hopfield",
           "newton_raphson", "hybrid", "polynomial", "polynomial_order3")


@functools.lru_cache(maxsize=4)
def run(seed: int, quick: bool = False) -> Calibration:
    """The calibration of the default simulation with ``seed`` (``quick``: fewer training epochs)."""
    return calibrate(simulate_dataset(seed), seed, quick)


def calibrate(data: Dataset, seed: int, quick: bool = False, methods=METHODS, hidden: int = 6,
              training=None, hybrid_hidden: int = HYBRID_HIDDEN) -> Calibration:
    """Identify, compute the optimisation targets, train and build the compensators of ``methods``.

    Parameters
    ----------
    data : Dataset
    seed : int or numpy.random.SeedSequence
        Draws the networks' initial weights.
    quick : bool
        Fewer training epochs (tests).
    methods : sequence of str
        Which compensators to build (training is skipped for the others).
    hidden : int
        Summing units per pi-sigma network.
    hybrid_hidden : int
        Summing units per network of the hybrid.
    training : array_like of int, optional
        Training poses (indices into the data set); default the data set's 144.
    """
    nominal = puma560()
    model = nominal.with_hayati()
    ident = data.measurements.subset(data.subsets.identification)
    ident_paper = identify(model, ident, PAPER_WEIGHTS)
    ident_ours = identify(model, ident, PoseWeights(), frames=True)
    for res in (ident_paper, ident_ours):
        if not res.success:
            raise RuntimeError(f"identification failed: {res.status}")
    tr = data.subsets.training if training is None else np.asarray(training)
    optimisation = BatchedOptimisation(ident_ours.robot)
    targets = optimisation.compensate(data.desired[tr], data.q_nominal[tr], data.measurements.T[tr])
    # a pose whose optimisation did not converge has no target: it is left out of the training set
    dropped = int((~targets.success).sum())
    tr = tr[targets.success]
    if tr.size < 10:
        raise RuntimeError(f"optimisation of the training poses failed: {targets.counts()}")
    q_train, dq_train = data.q_nominal[tr], targets.dq[targets.success]
    lms_epochs = 200 if quick else LMS_EPOCHS
    lm_iterations = 30 if quick else LM_ITERATIONS
    init = int(seed.generate_state(1)[0]) if isinstance(seed, np.random.SeedSequence) else int(seed)
    seconds = {}

    def timed(name, fit):
        t0 = time.perf_counter()
        out = fit()
        seconds[name] = time.perf_counter() - t0
        return out

    builders = {
        "before": lambda: None,
        "kinematic_calibration": lambda: KinematicCalibration(ident_paper.robot),
        "optimisation": lambda: optimisation,
        "pisigma": lambda: PiSigma(hidden=hidden, training="lm", epochs=lm_iterations, seed=init).fit(
            q_train, dq_train),
        "pisigma_lms": lambda: PiSigma(hidden=hidden, training="lms", epochs=lms_epochs, seed=init).fit(
            q_train, dq_train),
        "pisigma_ridge": lambda: PiSigma(hidden=hidden, training="lm", epochs=lm_iterations, seed=init,
                                         ridge=RIDGE).fit(q_train, dq_train),
        "hopfield": lambda: Hopfield(nominal, ident_paper.robot, **PAPER_HOPFIELD),
        "newton_raphson": lambda: NewtonRaphson(nominal, ident_paper.robot, iterations=2),
        "hybrid": lambda: Hybrid(KinematicCalibration(ident_ours.robot),
                                 PiSigma(hidden=hybrid_hidden, training="lm", epochs=lm_iterations, seed=init,
                                         ridge=HYBRID_RIDGE)).fit(data.desired[tr], q_train, dq_train),
        "polynomial": lambda: PolynomialCompensator().fit(q_train, dq_train),
        "polynomial_order3": lambda: PolynomialCompensator(order=3).fit(q_train, dq_train),
    }
    comps = {name: timed(name, builders[name]) for name in methods}
    return Calibration(data, ident_paper, ident_ours, dq_train, comps, seconds, tr, dropped)
