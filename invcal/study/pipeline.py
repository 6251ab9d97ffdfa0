"""The paper's whole calibration, run once per seed and shared by the studies.

``run(seed)`` simulates the measurement campaign on the disjoint pose sets
of :func:`invcal.measure.datasets.study_dataset`, identifies the robot the
paper's way and ours, computes the optimisation targets of the training
poses, trains the networks and builds every compensator of Table 3, with
the hyper-parameters chosen by the tuning study (:class:`Tuned`, read from
``results/tuning.csv``). The result is cached in memory per ``(seed, quick,
tuned, config)``, so ``invcal reproduce`` runs it once for all studies.

Which identified model each method uses:

* the paper's methods (kinematic calibration, Newton-Raphson, Hopfield) use
  the paper's identification: the 24 D-H errors (Hayati's β for the parallel
  joints 2 and 3), ``Q = I`` with mm and rad;
* the optimisation compensation, whose targets train the networks, uses
  ours: the D-H errors plus the base and tool frames, with the balanced
  ``Q`` (:class:`invcal.identify.identification.PoseWeights`); Table 3's
  ``optimisation`` is solved by IPOPT on the CasADi model
  (:class:`~invcal.compensate.optimisation.IpoptOptimisation`), the
  training targets by the batched Levenberg-Marquardt engine, which
  :mod:`invcal.study.table3_seeds` cross-checks against IPOPT on every
  training pose;
* the practitioner's model-based baselines identify the D-H errors with the
  base and tool frames (``kinematic_calibration_frames``), and with a
  compliance of joints 2 and 3 as well (``compliance``), each with its own
  tuned ``Q``; the hybrid's model is whichever of the two the tuning chose.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field, fields

import numpy as np

from ..compensate.defaults import HYBRID_HIDDEN, HYBRID_RIDGE, RIDGE
from ..compensate.hopfield import Hopfield
from ..compensate.hybrid import Hybrid
from ..compensate.newton import NewtonRaphson
from ..compensate.optimisation import (
    BatchedOptimisation,
    IpoptOptimisation,
    KinematicCalibration,
)
from ..compensate.pisigma import PiSigma
from ..compensate.polynomial import PolynomialCompensator
from ..evaluate.accuracy import evaluate
from ..identify.identification import (
    PAPER_WEIGHTS,
    IdentificationResult,
    PoseWeights,
    identify,
)
from ..measure.datasets import Dataset, study_dataset
from ..measure.robot_draws import drawn_config
from ..measure.simulation import SimulationConfig
from ..model.puma560 import puma560

#: The paper's Hopfield settings (section 4.2): Q = I, Λ = 0, μ_i = 1e6, dq(0) = 0.
PAPER_HOPFIELD = {"Q": (1.0,) * 6, "Lam": 0.0, "mu": 1e6}
#: LMS epochs of Fig. 4 and the stronger training's LM iterations.
LMS_EPOCHS, LM_ITERATIONS = 5000, 200
#: The seed of the paper's own table (the default simulated robot: Table 2's errors).
PAPER_SEED = 1996
#: Seeds of the tables reported over several robots (each a robot drawn by
#: :func:`invcal.measure.robot_draws.drawn_config`), and the seeds the
#: hyper-parameters are tuned on: disjoint from each other and from ``PAPER_SEED``.
REPORT_SEEDS = tuple(range(2001, 2011))
TUNING_SEEDS = (3001, 3002, 3003)
#: The stream of a seed that draws its robot.
ROBOT_STREAM = 11


def seed_config(seed: int) -> SimulationConfig:
    """The simulated robot drawn for a report or tuning seed (:func:`~invcal.measure.robot_draws.drawn_config`).

    The paper's own table (:func:`run`, whatever its seed) uses the default robot instead: Table 2's errors.
    """
    return drawn_config(np.random.default_rng(np.random.SeedSequence([seed, ROBOT_STREAM])))


@dataclass(frozen=True)
class Tuned:
    """Hyper-parameters of the studies' compensators, as chosen by ``studies/tuning.py``.

    The defaults are the values before any tuning (the library's defaults,
    :mod:`invcal.compensate.defaults`); the tuning study starts from them and
    the reporting studies read the chosen ones from ``results/tuning.csv``
    (:func:`invcal.study.tuning.read_tuned`). Frozen, so a run is cached per setting.
    """

    #: ``Q``'s balance L (mm/rad) of our identification, whose model the optimisation (eq. 5) uses for
    #: Table 3's ``optimisation`` and every network's training targets. The optimisation is given the same
    #: ``Q``, which does not change its solution (six joints, a reachable target: the error is zeroed).
    optimisation_L: float = 500.0
    #: ``Q``'s balance L (mm/rad) of the identification of each model-based baseline.
    kinematic_calibration_frames_L: float = 500.0
    compliance_L: float = 500.0
    #: Weight decay of ``pisigma_ridge``.
    pisigma_ridge: float = RIDGE
    #: The hybrid's model-based part, its network's summing units (0: no network, the model alone)
    #: and weight decay.
    hybrid_base: str = "kinematic_calibration_frames"
    hybrid_hidden: int = HYBRID_HIDDEN
    hybrid_ridge: float = HYBRID_RIDGE
    #: Polynomial over all joints (re-encoded inputs): total degree and ridge.
    polynomial_order: int = 3
    polynomial_ridge: float = 1e-3
    #: Gaussian process kernel; MLP hidden layers and weight decay.
    gp_kernel: str = "matern52"
    mlp_hidden: tuple = (32,)
    mlp_alpha: float = 1e-3
    #: Figs. 7-9's regularised Hopfield network: Λ = hopfield_lambda I.
    hopfield_lambda: float = 0.01

    def replace(self, **changes) -> Tuned:
        """A copy with some hyper-parameters changed (an unknown name is a ValueError)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown hyper-parameter {min(unknown)!r}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


@dataclass
class Calibration:
    """Everything the studies need from one calibration run."""

    data: Dataset
    ident_paper: IdentificationResult
    ident_ours: IdentificationResult
    train_targets: np.ndarray  #: (P, 6) optimisation corrections of the training poses (rad), batched LM
    compensators: dict
    fit_seconds: dict = field(default_factory=dict)
    training: np.ndarray = None  #: the training poses used (indices into the data set)
    dropped_training: int = 0  #: training poses left out because their optimisation did not converge
    tuned: Tuned = field(default_factory=Tuned)
    #: The batched LM engine of the optimisation (the fast one; Table 3's ``optimisation`` is IPOPT's).
    fast_optimisation: BatchedOptimisation = None
    #: Identifications of the model-based baselines, by method.
    baseline_identifications: dict = field(default_factory=dict)
    #: The batched LM's status at each training target.
    train_status: np.ndarray = None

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
        if name in MEASUREMENT_METHODS:
            return comp.compensate(T, q0, self.data.measurements.T[index])
        return comp.compensate(T, q0)

    def errors(self, name, index):
        """Position (mm) and orientation (deg) errors reached on the true robot."""
        res = self.compensate(name, index)
        return evaluate(self.truth, self.data.desired[index], res.q)


#: Every method of Table 3, in its order: the paper's, ours, then the practitioner's baselines.
METHODS = ("before", "kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "pisigma_ridge", "hopfield",
           "newton_raphson", "hybrid", "polynomial", "kinematic_calibration_frames", "compliance",
           "polynomial_all", "gp", "mlp")
#: Methods that use the pose measured at ``q0`` (the paper's optimisation).
MEASUREMENT_METHODS = ("optimisation",)
#: The model-based baselines (no learning), among which the hybrid's model is chosen.
MODEL_BASELINES = ("kinematic_calibration_frames", "compliance")
#: The learned baselines a practitioner would try on the same inputs and targets.
LEARNED_BASELINES = ("polynomial_all", "gp", "mlp")


@functools.lru_cache(maxsize=4)
def run(seed: int, quick: bool = False, tuned: Tuned = Tuned(), methods=METHODS) -> Calibration:
    """The calibration of the default simulated robot measured with ``seed`` (``quick``: fewer training epochs)."""
    return calibrate(study_dataset(seed, SimulationConfig()), seed, quick, methods=methods, tuned=tuned)


@dataclass
class Prepared:
    """What every compensator of a run is built from: identifications and the training targets."""

    data: Dataset
    seed: object
    quick: bool
    identification: object  #: the measurements of the identification poses (Measurements)
    ident_paper: IdentificationResult
    ident_ours: IdentificationResult
    optimisation: BatchedOptimisation
    training: np.ndarray
    q_train: np.ndarray
    dq_train: np.ndarray
    dropped: int
    #: The batched LM's status at each training target kept (``converged``).
    train_status: np.ndarray = None

    @property
    def init(self) -> int:
        """The networks' initial-weight seed."""
        s = self.seed
        return int(s.generate_state(1)[0]) if isinstance(s, np.random.SeedSequence) else int(s)


def prepare(data: Dataset, seed, quick: bool = False, training=None, optimisation_L: float = 500.0) -> Prepared:
    """Identify (the paper's way and ours) and compute the training poses' optimisation targets (batched LM).

    ``optimisation_L``: the balance of ``Q`` (mm/rad) of our identification and the optimisation.
    """
    model = puma560().with_hayati()
    ident = data.measurements.subset(data.subsets.identification)
    ident_paper = identify(model, ident, PAPER_WEIGHTS)
    weights = PoseWeights(optimisation_L)
    ident_ours = identify(model, ident, weights, frames=True)
    for res in (ident_paper, ident_ours):
        if not res.success:
            raise RuntimeError(f"identification failed: {res.status}")
    tr = data.subsets.training if training is None else np.asarray(training)
    optimisation = BatchedOptimisation(ident_ours.robot, weights=weights)
    targets = optimisation.compensate(data.desired[tr], data.q_nominal[tr], data.measurements.T[tr])
    # a pose whose optimisation did not converge has no target: it is left out of the training set
    dropped = int((~targets.success).sum())
    tr = tr[targets.success]
    if tr.size < 10:
        raise RuntimeError(f"optimisation of the training poses failed: {targets.counts()}")
    return Prepared(data, seed, quick, ident, ident_paper, ident_ours, optimisation, tr, data.q_nominal[tr],
                    targets.dq[targets.success], dropped, targets.status[targets.success])


def calibrate(data: Dataset, seed, quick: bool = False, methods=METHODS, hidden: int = 6,
              training=None, hybrid_hidden: int | None = None, tuned: Tuned = Tuned()) -> Calibration:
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
    training : array_like of int, optional
        Training poses (indices into the data set); default the data set's training set.
    hybrid_hidden : int, optional
        Summing units per network of the hybrid (default ``tuned.hybrid_hidden``).
    tuned : Tuned
        The hyper-parameters.
    """
    return build(prepare(data, seed, quick, training, tuned.optimisation_L), methods, tuned, hidden, hybrid_hidden)


def build(prep: Prepared, methods=METHODS, tuned: Tuned = Tuned(), hidden: int = 6,
          hybrid_hidden: int | None = None, reuse: dict | None = None) -> Calibration:
    """The :class:`Calibration` of ``methods`` built on ``prep`` with the hyper-parameters ``tuned``.

    ``reuse``: compensators already built on ``prep`` with the same settings, by method (the tuning
    study passes the hybrid's model-based part, so that each hybrid candidate does not identify it again).
    """
    data, ident_paper, ident_ours = prep.data, prep.ident_paper, prep.ident_ours
    nominal = puma560()
    model = nominal.with_hayati()
    ident = prep.identification
    tr, q_train, dq_train = prep.training, prep.q_train, prep.dq_train
    lms_epochs = 200 if prep.quick else LMS_EPOCHS
    lm_iterations = 30 if prep.quick else LM_ITERATIONS
    init = prep.init
    hybrid_hidden = tuned.hybrid_hidden if hybrid_hidden is None else hybrid_hidden
    seconds, baseline_ident = {}, {}

    def timed(name, fit):
        t0 = time.perf_counter()
        out = fit()
        seconds[name] = time.perf_counter() - t0
        return out

    def frames_calibration():
        res = identify(model, ident, PoseWeights(tuned.kinematic_calibration_frames_L), frames=True)
        if not res.success:
            raise RuntimeError(f"identification of kinematic_calibration_frames failed: {res.status}")
        baseline_ident["kinematic_calibration_frames"] = res
        return KinematicCalibration(res.robot)

    def compliance():
        from ..compensate.compliance import fit_compliant_calibration

        res, comp = fit_compliant_calibration(model, ident, PoseWeights(tuned.compliance_L), frames=True)
        baseline_ident["compliance"] = res
        return comp

    def hybrid():
        base = comps.get(tuned.hybrid_base)
        if base is None:
            base = {"kinematic_calibration_frames": frames_calibration, "compliance": compliance}[tuned.hybrid_base]()
        if hybrid_hidden == 0:  # the tuning declined the network: the hybrid is its model alone
            return base
        return Hybrid(base, PiSigma(hidden=hybrid_hidden, training="lm", epochs=lm_iterations, seed=init,
                                    ridge=tuned.hybrid_ridge)).fit(data.desired[tr], q_train, dq_train)

    def regression(kind):
        import warnings

        from ..compensate.regression import GaussianProcessCompensator, MLPCompensator

        # scikit-learn's convergence notes are kept in the fit's ``fit_warnings_``, not printed per fit
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if kind == "gp":
                return GaussianProcessCompensator(kernel=tuned.gp_kernel, seed=init).fit(q_train, dq_train)
            return MLPCompensator(hidden=tuple(tuned.mlp_hidden), alpha=tuned.mlp_alpha, seed=init).fit(
                q_train, dq_train)

    builders = {
        "before": lambda: None,
        "kinematic_calibration": lambda: KinematicCalibration(ident_paper.robot),
        "optimisation": lambda: IpoptOptimisation(ident_ours.robot, weights=prep.optimisation.weights),
        "pisigma": lambda: PiSigma(hidden=hidden, training="lm", epochs=lm_iterations, seed=init).fit(
            q_train, dq_train),
        "pisigma_lms": lambda: PiSigma(hidden=hidden, training="lms", epochs=lms_epochs, seed=init).fit(
            q_train, dq_train),
        "pisigma_ridge": lambda: PiSigma(hidden=hidden, training="lm", epochs=lm_iterations, seed=init,
                                         ridge=tuned.pisigma_ridge).fit(q_train, dq_train),
        "hopfield": lambda: Hopfield(nominal, ident_paper.robot, **PAPER_HOPFIELD),
        "newton_raphson": lambda: NewtonRaphson(nominal, ident_paper.robot, iterations=2),
        "hybrid": hybrid,
        "polynomial": lambda: PolynomialCompensator().fit(q_train, dq_train),
        "kinematic_calibration_frames": frames_calibration,
        "compliance": compliance,
        "polynomial_all": lambda: PolynomialCompensator(order=tuned.polynomial_order, groups="all",
                                                        inputs="reencoded", ridge=tuned.polynomial_ridge).fit(
            q_train, dq_train),
        "gp": lambda: regression("gp"),
        "mlp": lambda: regression("mlp"),
    }
    unknown = [m for m in methods if m not in builders]
    if unknown:
        raise ValueError(f"unknown method {unknown[0]!r}")
    comps = dict(reuse or {})
    # the model-based baselines first, so that the hybrid reuses the one it is built on
    for name in sorted(methods, key=lambda m: m != tuned.hybrid_base):
        if name not in comps:
            comps[name] = timed(name, builders[name])
    comps = {name: comps[name] for name in methods}
    return Calibration(data, ident_paper, ident_ours, dq_train, comps, seconds, tr, prep.dropped, tuned,
                       prep.optimisation, baseline_ident, prep.train_status)
