"""A practitioner's regression baselines for the joint corrections: a Gaussian process and an MLP (scikit-learn).

Both learn the map from the controller's nominal joint values ``q0`` ``(P, n)``
(rad; mm for a prismatic joint) to the joint corrections ``dq`` ``(P, n)`` (the
per-point optimisation's targets, rad; mm for a prismatic joint's correction),
as :class:`~invcal.compensate.pisigma.PiSigma` and
:class:`~invcal.compensate.polynomial.PolynomialCompensator` do, on the same
inputs:

* **inputs**: the shared re-encoding of :mod:`invcal.compensate.encoding`
  (half-angle sines about each joint's circular mean, a prismatic joint's
  training range onto [-1, 1], then standardised on the training set);
* **outputs**: standardised per joint, ``y_i = (dq_i - mean_i) / std_i`` over the
  training set, so that the six corrections (whose sizes differ by a factor
  of ~4 on the Puma 560, and which may mix rad and mm) are on one scale and
  **one model fits all ``n`` joints**: one MLP with ``n`` outputs; one Gaussian
  process whose kernel hyper-parameters are shared by the ``n`` outputs
  (their log marginal likelihoods summed) unless ``per_joint=True``.

``compensate(T_desired, q0)`` returns ``q0 + predict(q0)`` with status ``"ok"``
(a fixed evaluation), whatever the training's convergence: that is reported by
the estimator (``fit_warnings_``, and the MLP's ``converged_``), not hidden.

scikit-learn is imported inside ``fit`` only, so importing :mod:`invcal` does
not import it. Randomness comes from ``seed`` only (``random_state``): the same
seed and data give the same numbers. During ``fit`` BLAS runs on one thread
(``threadpoolctl``, a scikit-learn dependency): the matrices are ~144 x 144,
where threads only add overhead (measured 3-10 times slower on a loaded
two-core machine), and the result then does not depend on the machine's
thread count. Nothing is pickled: these baselines are refitted, not saved.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np

from .base import CompensationResult, Compensator, check_inputs
from .encoding import JointEncoder

#: The Gaussian process's kernels: ``kernel`` name -> Matern ``nu`` (``None``: the squared exponential, RBF).
KERNELS = {"rbf": None, "matern32": 1.5, "matern52": 2.5}
#: Bounds of the hyper-parameters, in standardised inputs and outputs. Length scales: from a tenth of an input's
#: standard deviation (below, 144 poses in 6 dimensions cannot pin a function) to 1000 (the input irrelevant).
LENGTH_SCALE_BOUNDS = (1e-1, 1e3)
#: Signal variance of the standardised outputs: ~1 expected; the upper bound leaves room for long length scales.
CONSTANT_BOUNDS = (1e-2, 1e5)
#: White-noise variance, as a share of each output's variance: the targets are converged optimisations,
#: nearly noise-free, so the lower bound is tiny (a fit at it is reported in ``fit_warnings_``).
NOISE_BOUNDS = (1e-10, 1.0)


def check_training(q0, dq):
    """``q0``, ``dq`` as float arrays of one shape ``(P, n)``, ``P >= 2``, finite; else ``ValueError`` naming them."""
    q0, dq = np.asarray(q0, dtype=float), np.asarray(dq, dtype=float)
    if q0.ndim != 2 or dq.shape != q0.shape or q0.shape[0] < 2 or q0.shape[1] < 1:
        raise ValueError(f"need q0 (P, n) and dq (P, n) of the same shape with P >= 2, got {q0.shape} and "
                         f"{dq.shape}")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(dq))):
        raise ValueError("q0 and dq must be finite")
    return q0, dq


def check_seed(seed) -> int:
    """``seed`` as a non-negative int (a ``random_state``), else ``ValueError``: no seed-less randomness."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"seed must be an int in [0, 2**32), got {seed!r}")
    return int(seed)


@contextlib.contextmanager
def recorded_warnings(into: list):
    """Collect the warnings raised inside the block as ``"Category: message"`` strings in ``into``, and raise
    them again after it (recorded and shown, never swallowed)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        into.append(f"{w.category.__name__}: {w.message}")
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


@contextlib.contextmanager
def one_blas_thread():
    """BLAS on one thread inside the block (module docstring)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


class _LearnedCorrections(Compensator):
    """Shared by the baselines: the input encoding, the output standardisation, ``predict``, ``compensate``."""

    def _prepare(self, q0, dq, joint_units):
        """Fit the encoder and output scaling; the standardised inputs and outputs ``(P, n)`` each."""
        q0, dq = check_training(q0, dq)
        self.encoder_ = JointEncoder().fit(q0, joint_units)
        self.n_ = q0.shape[1]
        self.output_mean_ = dq.mean(axis=0)
        std = dq.std(axis=0)
        self.output_scale_ = np.where(std > 0, std, 1.0)
        self.fit_warnings_ = []
        return self.encoder_.transform(q0), (dq - self.output_mean_) / self.output_scale_

    def _inputs(self, q0):
        """``(flat standardised inputs (N, n), batch shape)`` of query joints ``q0`` ``(..., n)``."""
        q0 = np.asarray(q0, dtype=float)
        if q0.ndim < 1 or q0.shape[-1] != self.n_:
            raise ValueError(f"q0 must have shape (..., {self.n_}), got {q0.shape}")
        return self.encoder_.transform(q0.reshape(-1, self.n_)), q0.shape[:-1]

    def _standardised_prediction(self, Z):  # pragma: no cover - interface
        raise NotImplementedError

    def predict(self, q0) -> np.ndarray:
        """Joint corrections ``(..., n)`` (rad; mm for a prismatic joint) at nominal joints ``q0`` ``(..., n)``."""
        Z, batch = self._inputs(q0)
        Y = self._standardised_prediction(Z)
        return (Y * self.output_scale_ + self.output_mean_).reshape(batch + (self.n_,))

    def compensate(self, T_desired, q0) -> CompensationResult:
        """``q = q0 + predict(q0)`` for ``T_desired`` ``(..., 4, 4)`` (mm; not used) and ``q0`` ``(..., n)``.

        Every finite row has status ``"ok"`` (a fixed evaluation), also when the training did not converge
        (see ``fit_warnings_``).
        """
        T_desired, q0 = check_inputs(T_desired, q0, self.n_)
        return CompensationResult.build(self.name, q0, self.predict(q0), np.full(q0.shape[:-1], "ok"),
                                        np.zeros(q0.shape[:-1], int))


class GaussianProcessCompensator(_LearnedCorrections):
    """Gaussian-process regression of the joint corrections (scikit-learn's ``GaussianProcessRegressor``).

    Kernel ``C * k(x, x') + W``: a constant (signal variance) times a squared-exponential (``"rbf"``) or
    Matern (``"matern32"``, ``"matern52"``) kernel with one length scale per input (ARD, in standardised
    inputs), plus white noise; the ``n + 2`` hyper-parameters are fitted by maximising the log marginal
    likelihood (scikit-learn's L-BFGS-B, from the initial values ``C = 1``, length scales 1, ``W = 1e-4`` and
    ``n_restarts`` more starts drawn log-uniformly within the bounds :data:`LENGTH_SCALE_BOUNDS`,
    :data:`CONSTANT_BOUNDS`, :data:`NOISE_BOUNDS`). Zero prior mean on the standardised outputs.

    **One GP for all joints (default) or one per joint.** With ``per_joint=False`` one kernel serves the
    ``n`` standardised outputs (one factorisation per likelihood evaluation; the outputs' likelihoods
    summed); with ``per_joint=True`` each joint has its own GP, length scales and noise (realistic: the
    wrist's corrections vary faster than the base's), at about ``n`` times the cost. The default is the
    shared GP, for the studies' time budget (one fit per seed and candidate).

    Parameters
    ----------
    kernel : {"rbf", "matern32", "matern52"}
        The stationary kernel (Matern ``nu = 3/2`` or ``5/2``).
    n_restarts : int
        Restarts of the hyper-parameter optimiser (``n_restarts_optimizer``), ``>= 0``.
    seed : int
        ``random_state`` of the restarts' starting points (per joint, ``per_joint=True``: the ``n`` states
        of ``numpy.random.SeedSequence(seed).generate_state(n)``).
    per_joint : bool
        One GP per joint instead of one for all (above).

    Attributes
    ----------
    models_ : list of sklearn.gaussian_process.GaussianProcessRegressor
        The fitted GP (one, or ``n`` with ``per_joint``); ``models_[k].kernel_`` its fitted kernel.
    log_marginal_likelihood_ : ndarray, shape (len(models_),)
        At the fitted hyper-parameters (standardised outputs).
    noise_ : ndarray, shape (n,)
        The fitted white-noise standard deviation per joint, in the joint's units (rad; mm for a prismatic
        joint's correction).
    encoder_ : JointEncoder
    output_mean_, output_scale_ : ndarray, shape (n,)
        Mean and standard deviation of each joint's training corrections (rad; mm).
    fit_warnings_ : list of str
        Every warning of the fit (e.g. a hyper-parameter at its bound, an optimiser that stopped early),
        also shown as a warning.
    n_ : int
    """

    name = "gaussian_process"

    def __init__(self, kernel="rbf", n_restarts=2, seed=0, per_joint=False):
        self.kernel = kernel
        self.n_restarts = n_restarts
        self.seed = seed
        self.per_joint = per_joint

    def _kernel(self, n):
        from sklearn.gaussian_process.kernels import (
            RBF,
            ConstantKernel,
            Matern,
            WhiteKernel,
        )

        nu = KERNELS[self.kernel]
        shape = (RBF(np.ones(n), LENGTH_SCALE_BOUNDS) if nu is None
                 else Matern(np.ones(n), LENGTH_SCALE_BOUNDS, nu=nu))
        return ConstantKernel(1.0, CONSTANT_BOUNDS) * shape + WhiteKernel(1e-4, NOISE_BOUNDS)

    def fit(self, q0, dq, joint_units=None) -> GaussianProcessCompensator:
        """Fit on nominal joints ``q0`` ``(P, n)`` and corrections ``dq`` ``(P, n)``.

        Parameters
        ----------
        q0 : array_like, shape (P, n)
            Nominal joint values (rad; mm for a prismatic joint).
        dq : array_like, shape (P, n)
            Target corrections (rad; mm for a prismatic joint).
        joint_units : sequence of str, optional
            ``"rad"`` or ``"mm"`` per joint (a robot's ``joint_units``); default all ``"rad"``.

        Returns
        -------
        self
        """
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {tuple(KERNELS)}, got {self.kernel!r}")
        if isinstance(self.n_restarts, bool) or not isinstance(self.n_restarts, (int, np.integer)) \
                or self.n_restarts < 0:
            raise ValueError(f"n_restarts must be an int >= 0, got {self.n_restarts!r}")
        seed = check_seed(self.seed)
        from sklearn.gaussian_process import GaussianProcessRegressor

        Z, Y = self._prepare(q0, dq, joint_units)
        n = self.n_
        if self.per_joint:
            states = np.random.SeedSequence(seed).generate_state(n)
            tasks = [(Y[:, j], int(states[j])) for j in range(n)]
        else:
            tasks = [(Y, seed)]
        self.models_ = []
        with one_blas_thread(), recorded_warnings(self.fit_warnings_):
            for y, state in tasks:
                gp = GaussianProcessRegressor(kernel=self._kernel(n), n_restarts_optimizer=int(self.n_restarts),
                                              random_state=state)
                self.models_.append(gp.fit(Z, y))
        self.log_marginal_likelihood_ = np.array([gp.log_marginal_likelihood_value_ for gp in self.models_])
        noise = np.array([gp.kernel_.k2.noise_level for gp in self.models_])  # share of each output's variance
        self.noise_ = np.sqrt(np.broadcast_to(noise, (n,))) * self.output_scale_
        return self

    def _standardised_prediction(self, Z, return_std=False):
        if not self.per_joint:
            return self.models_[0].predict(Z, return_std=return_std)
        out = [gp.predict(Z, return_std=return_std) for gp in self.models_]
        if return_std:
            return np.stack([m for m, _ in out], axis=-1), np.stack([s for _, s in out], axis=-1)
        return np.stack(out, axis=-1)

    def predict(self, q0, return_std=False):
        """Posterior-mean joint corrections ``(..., n)`` (rad; mm for a prismatic joint) at ``q0`` ``(..., n)``.

        With ``return_std``: also the posterior standard deviation ``(..., n)`` (same units; it includes the
        fitted white noise, the kernel's part).
        """
        if not return_std:
            return super().predict(q0)
        Z, batch = self._inputs(q0)
        mean, std = self._standardised_prediction(Z, return_std=True)
        std = np.broadcast_to(np.reshape(std, (Z.shape[0], -1)), (Z.shape[0], self.n_))
        shape = batch + (self.n_,)
        return ((mean * self.output_scale_ + self.output_mean_).reshape(shape),
                (std * self.output_scale_).reshape(shape))


class MLPCompensator(_LearnedCorrections):
    """A multilayer perceptron of the joint corrections (scikit-learn's ``MLPRegressor``, L-BFGS).

    One network with ``n`` linear outputs (the standardised corrections) on the ``n`` re-encoded inputs,
    trained by L-BFGS on ``1/2 mean |y - t|^2 + alpha / (2 P) |W|^2`` (scikit-learn's loss; ``W`` every
    weight, not the biases), starting from weights drawn with ``seed``.

    Parameters
    ----------
    hidden : tuple of int
        Units per hidden layer (``hidden_layer_sizes``).
    alpha : float
        L2 penalty (above).
    max_iter : int
        Most L-BFGS iterations.
    seed : int
        ``random_state``: the initial weights. The same seed and data give identical predictions.
    activation : {"tanh", "relu", "logistic", "identity"}
        Hidden units' activation; ``"tanh"`` (default) for a smooth map (on the default simulation its
        held-out error is about half ``"relu"``'s).

    Attributes
    ----------
    model_ : sklearn.neural_network.MLPRegressor
    n_iter_ : int
        L-BFGS iterations run.
    converged_ : bool
        False when scikit-learn reported a ``ConvergenceWarning`` (e.g. ``max_iter`` reached) or ``n_iter_``
        reached ``max_iter``; ``compensate`` still returns the network's values.
    loss_ : float
        Final training loss (standardised outputs, with the penalty).
    fit_warnings_ : list of str
        Every warning of the fit, also shown as a warning.
    encoder_ : JointEncoder
    output_mean_, output_scale_ : ndarray, shape (n,)
        Mean and standard deviation of each joint's training corrections (rad; mm).
    n_ : int
    """

    name = "mlp"

    def __init__(self, hidden=(32,), alpha=1e-3, max_iter=2000, seed=0, activation="tanh"):
        self.hidden = hidden
        self.alpha = alpha
        self.max_iter = max_iter
        self.seed = seed
        self.activation = activation

    def fit(self, q0, dq, joint_units=None) -> MLPCompensator:
        """Train on nominal joints ``q0`` ``(P, n)`` and corrections ``dq`` ``(P, n)``.

        Parameters
        ----------
        q0 : array_like, shape (P, n)
            Nominal joint values (rad; mm for a prismatic joint).
        dq : array_like, shape (P, n)
            Target corrections (rad; mm for a prismatic joint).
        joint_units : sequence of str, optional
            ``"rad"`` or ``"mm"`` per joint (a robot's ``joint_units``); default all ``"rad"``.

        Returns
        -------
        self
        """
        seed = check_seed(self.seed)
        hidden = tuple(self.hidden) if np.ndim(self.hidden) else (self.hidden,)
        if not hidden or any(isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1
                             for h in hidden):
            raise ValueError(f"hidden must be a tuple of positive ints, got {self.hidden!r}")
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor

        Z, Y = self._prepare(q0, dq, joint_units)
        self.model_ = MLPRegressor(hidden_layer_sizes=hidden, activation=self.activation, solver="lbfgs",
                                   alpha=self.alpha, max_iter=self.max_iter, random_state=seed)
        with one_blas_thread(), recorded_warnings(self.fit_warnings_):
            self.model_.fit(Z, Y)
        self.n_iter_ = int(self.model_.n_iter_)
        self.loss_ = float(self.model_.loss_)
        self.converged_ = (self.n_iter_ < self.max_iter and
                           not any(w.startswith(ConvergenceWarning.__name__) for w in self.fit_warnings_))
        return self

    def _standardised_prediction(self, Z):
        return np.reshape(self.model_.predict(Z), (Z.shape[0], self.n_))
