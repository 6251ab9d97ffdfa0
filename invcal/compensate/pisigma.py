"""Pi-sigma networks (Ghosh & Shin 1992) for joint corrections, as section 3.1 uses them.

One network per joint correction ``dq_i`` (six in all), each with ``K = 6``
linear summing units and one product output unit without sigmoid::

    h_k = w_k . x + b_k,   y = s_out * prod_k h_k

so ``y`` is a polynomial of order ``K`` in the inputs ``x``, the joint angles
encoded by sinusoids: ``x_j = sin(q_j)`` (the paper's "one trigonometric
call"). ``K (n + 1) = 42`` weights per network, 252 in all; ``s_out``, the
RMS of the network's targets, scales them to unit size (a constant, not
trained).

Training, on the optimisation-compensation targets:

* ``"lms"``, the paper's rule: batch LMS, asynchronous: each step updates the
  weights of one summing unit only, by the gradient of the mean squared error
  over all patterns, cycling through the units once per epoch. The step of
  unit ``k`` is normalised by the mean of ``(prod_{j≠k} h_j)^2 |x̃|^2``
  (normalised LMS), so one learning rate works whatever the scales.
* ``"lm"``, the stronger training offered beside it: inputs rescaled, each
  angle encoded as ``sin(wrap(q_j - c_j) / 2)`` with ``c_j`` the circular
  mean of its training values and ``wrap`` into ``(-π, π]`` (one-to-one over ±180°
  and the same for ``q_j`` and ``q_j ± 2π``, where ``sin q_j`` is flat and
  two-to-one wherever a joint's range crosses ±90°, as joints 4 and 5 do in
  the calibration area) and standardised (zero mean, unit variance over the
  training set) — the shared :class:`~invcal.compensate.encoding.JointEncoder`,
  whose arrays the network keeps as ``input_centre_``, ``input_range_``,
  ``input_mean_``, ``input_scale_`` (:meth:`PiSigma.encoder`); the network started at
  the least-squares linear fit (one unit the fitted line, the others near 1)
  and all 42 weights of a network fitted jointly by Levenberg-Marquardt with
  the analytic Jacobian ``∂y/∂w_kj = s_out prod_{i≠k} h_i x̃_j``.

Both are deterministic given ``seed`` (it draws the initial weights).
Networks save to and load from JSON (no pickle): :meth:`PiSigma.save`.

**Prismatic joints** (a :class:`~invcal.model.chain.SerialChain`'s ``qK_mm``;
``fit(..., joint_units=...)``). A length has no period, so its sine means
nothing: a prismatic input is encoded linearly,
``s(q_j) = (q_j - c_j) / h_j`` with ``c_j`` the midpoint and ``h_j`` the half
of its training range (in ``[-1, 1]`` over the training set, as a sine is),
under both trainings (``"lm"`` then standardises it like the others). The
network's output for a prismatic joint is its correction in mm
(``output_scale_`` in mm), and its learning curve is in mm.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_text
from .base import CompensationResult, Compensator, check_inputs
from .encoding import (
    JointEncoder,
    check_joint_units,
    linear_range,
    wrap_angle,  # noqa: F401 (re-exported: it was defined here)
)

FORMAT = "invcal.compensate.pisigma/1"


def encode(q) -> np.ndarray:
    """The paper's input encoding ``x_j = sin(q_j)``, shape ``(..., n)``."""
    return np.sin(np.asarray(q, dtype=float))


def _augment(X):
    return np.concatenate([X, np.ones(X.shape[:-1] + (1,))], axis=-1)


def units(W, Xa):
    """Summing-unit outputs ``h`` ``(P, K)`` for weights ``W`` ``(K, d + 1)`` and inputs ``Xa`` ``(P, d + 1)``."""
    return Xa @ W.T


def product_except(H):
    """``prod_{j≠k} h_j`` for every ``k``: ``(P, K)`` (exact, also where some ``h_j = 0``)."""
    P, K = H.shape
    left = np.ones((P, K))
    right = np.ones((P, K))
    for k in range(1, K):
        left[:, k] = left[:, k - 1] * H[:, k - 1]
        right[:, K - 1 - k] = right[:, K - k] * H[:, K - k]
    return left * right


def network_output(W, Xa):
    """Product-unit output ``prod_k h_k`` (scaled units), ``(P,)``."""
    return np.prod(units(W, Xa), axis=1)


def weight_gradient(W, Xa, t, unit=None):
    """Gradient of ``1/2 mean (y - t)^2`` with respect to ``W`` ``(K, d + 1)`` (scaled units).

    With ``unit = k``: only row ``k`` ``(d + 1,)``, the step of the
    asynchronous LMS, and ``prod_{j≠k} h_j`` ``(P,)`` that normalises it.
    """
    H = units(W, Xa)
    err = np.prod(H, axis=1) - t
    if unit is None:
        return ((err[:, None] * product_except(H)).T @ Xa) / Xa.shape[0]
    others = product_except(H)[:, unit]
    return (err * others) @ Xa / Xa.shape[0], others


def _array(data, key, ndim=None, shape=None, positive=False):
    """``data[key]`` as a finite float array of the given shape, or ``ValueError`` naming the key."""
    if key not in data:
        raise ValueError(f"key {key!r}: missing")
    try:
        a = np.array(data[key], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"key {key!r}: not an array of numbers") from None
    if (ndim is not None and a.ndim != ndim) or (shape is not None and a.shape != shape):
        want = shape if shape is not None else f"{ndim} dimensions"
        raise ValueError(f"key {key!r}: shape {a.shape}, expected {want}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"key {key!r}: not finite")
    if positive and not np.all(a > 0):
        raise ValueError(f"key {key!r}: every entry must be positive")
    return a


class PiSigma(Compensator):
    """Six pi-sigma networks mapping nominal joint values to joint corrections.

    Parameters
    ----------
    hidden : int
        Summing units per network (the paper: 6).
    training : {"lms", "lm"}
        The paper's asynchronous batch LMS, or standardised inputs with
        Levenberg-Marquardt (module docstring).
    epochs : int
        LMS epochs (each updates every unit once) or LM iterations.
    learning_rate : float
        Normalised LMS step (``"lms"``).
    seed : int
        Draws the initial weights.
    ridge : float
        ``"lm"`` only: weight decay, ``ridge * P * |w|^2`` added to the
        squared error (``P`` training poses; the input weights, not the
        biases). The calibration grid samples each orientation dimension at
        two values only, so a network fitted exactly to it is free to do
        anything between them: on-grid test poses do not show it, poses off
        the grid do (``results/REPORT.md``). Some ridge keeps the network
        smooth between the samples.

    Attributes
    ----------
    weights_ : ndarray, shape (n_outputs, hidden, n + 1)
    input_mean_, input_scale_ : ndarray, shape (n,)
    input_units_ : tuple of str, length n
        ``"rad"`` or ``"mm"`` (prismatic, encoded linearly) per input.
    input_range_ : ndarray, shape (n,)
        Half the training range of a prismatic input (mm); 1 for the others.
    output_scale_ : ndarray, shape (n_outputs,)
    learning_curve_ : ndarray, shape (epochs + 1, n_outputs)
        RMS training error (deg; mm for a prismatic joint's correction) of each network, before training and
        after each epoch.
    """

    name = "pisigma"

    def __init__(self, hidden=6, training="lms", epochs=5000, learning_rate=0.05, seed=0, ridge=0.0):
        self.hidden = hidden
        self.training = training
        self.epochs = epochs
        self.learning_rate = learning_rate
        self.seed = seed
        self.ridge = ridge

    # ------------------------------------------------------------------ fit
    def _linear(self) -> np.ndarray:
        """Indices of the prismatic (linearly encoded) inputs."""
        units = getattr(self, "input_units_", None)
        return np.flatnonzero([u == "mm" for u in units]) if units else np.zeros(0, dtype=int)

    def encoder(self) -> JointEncoder:
        """The ``"lm"`` input encoding as a :class:`~invcal.compensate.encoding.JointEncoder` on this
        network's arrays (``input_centre_``, ``input_range_``, ``input_mean_``, ``input_scale_``, not
        copies): ``encoder().transform(q)`` is the standardised input ``x`` ``(..., n)`` of ``q`` ``(..., n)``."""
        if self.training != "lm":
            raise ValueError(f"encoder(): the shared encoding is training 'lm''s, this network's is {self.training!r}")
        units = getattr(self, "input_units_", None) or ("rad",) * self.input_centre_.size
        return JointEncoder.from_parameters(units, self.input_centre_, self.input_range_, self.input_mean_,
                                            self.input_scale_)

    def _encode(self, q):
        if self.training == "lm":
            return self.encoder().raw(q)
        X = encode(q)
        lin = self._linear()
        if lin.size:
            X[..., lin] = (np.asarray(q, dtype=float)[..., lin] - self.input_centre_[lin]) / self.input_range_[lin]
        return X

    def _inputs(self, q):
        return _augment((self._encode(q) - self.input_mean_) / self.input_scale_)

    def fit(self, q0, dq, joint_units=None) -> PiSigma:
        """Train on nominal joint values ``q0`` ``(P, n)`` and target corrections ``dq`` ``(P, m)``.

        ``joint_units``: ``"rad"`` or ``"mm"`` per input (a robot's ``joint_units``; default all rad);
        when ``m == n`` the outputs are the corrections of the same joints, in the same units.
        """
        q0, dq = np.asarray(q0, dtype=float), np.asarray(dq, dtype=float)
        if q0.ndim != 2 or dq.ndim != 2 or q0.shape[0] != dq.shape[0]:
            raise ValueError(f"need q0 (P, n) and dq (P, m), got {q0.shape} and {dq.shape}")
        if self.training not in ("lms", "lm"):
            raise ValueError(f"training must be 'lms' or 'lm', got {self.training!r}")
        d = q0.shape[1]
        units = check_joint_units(joint_units, d)
        self.input_units_ = units
        if self.training == "lm":
            # the shared re-encoding (invcal.compensate.encoding): angles centred on their circular mean
            # and halved before the sine, so the encoding is one-to-one over ±180° (sin q is flat and
            # two-to-one where q crosses ±90°); lengths linear; then standardised
            enc = JointEncoder().fit(q0, units)
            self.input_centre_, self.input_range_ = enc.centre_, enc.half_range_
            self.input_mean_, self.input_scale_ = enc.mean_, enc.scale_
        else:
            self.input_centre_ = np.zeros(d)
            self.input_range_ = np.ones(d)
            self.input_mean_, self.input_scale_ = np.zeros(d), np.ones(d)
            lin = self._linear()
            if lin.size:  # lengths: linear, the training range onto [-1, 1]
                self.input_centre_[lin], self.input_range_[lin] = linear_range(q0[:, lin])
        Xa = self._inputs(q0)
        rms = np.sqrt(np.mean(dq**2, axis=0))
        self.output_scale_ = np.where(rms > 0, rms, 1.0)
        T = dq / self.output_scale_
        rng = np.random.default_rng(self.seed)
        m = dq.shape[1]
        self.weights_ = np.empty((m, self.hidden, d + 1))
        curves = np.empty((self.epochs + 1, m))
        for i in range(m):
            W = np.zeros((self.hidden, d + 1))
            W[:, :d] = rng.uniform(-0.1, 0.1, (self.hidden, d))
            W[:, d] = 1.0
            if self.training == "lm":
                # start from the best linear fit: unit 1 the least-squares line, the others ~1
                W[0] = np.linalg.lstsq(Xa, T[:, i], rcond=None)[0]
                W[1:, :d] *= 0.1
            train = self._lms if self.training == "lms" else self._lm
            W, curve = train(W, Xa, T[:, i])
            self.weights_[i] = W
            length = m == d and units[i] == "mm"
            curves[:, i] = curve * self.output_scale_[i] if length else np.degrees(curve * self.output_scale_[i])
        self.learning_curve_ = curves
        return self

    def _lms(self, W, Xa, t):
        curve = [np.sqrt(np.mean((network_output(W, Xa) - t) ** 2))]
        xnorm2 = np.sum(Xa**2, axis=1)
        for _ in range(self.epochs):
            for k in range(self.hidden):
                grad, others = weight_gradient(W, Xa, t, unit=k)
                norm = np.mean(others**2 * xnorm2) + 1e-12
                W[k] -= self.learning_rate * grad / norm
            curve.append(np.sqrt(np.mean((network_output(W, Xa) - t) ** 2)))
        return W, np.array(curve)

    def _lm(self, W, Xa, t):
        shape = W.shape
        w = W.ravel().copy()
        lam = 1e-3
        # ridge: alpha * P * |input weights|^2 (not the biases) as extra residuals
        penalised = np.ones(shape)
        penalised[:, -1] = 0.0
        penalised = penalised.ravel()
        scale = np.sqrt(self.ridge * Xa.shape[0])

        def residual_and_jacobian(w):
            Wm = w.reshape(shape)
            H = units(Wm, Xa)
            r = np.prod(H, axis=1) - t
            Jac = (product_except(H)[:, :, None] * Xa[:, None, :]).reshape(Xa.shape[0], -1)
            if self.ridge > 0:
                return np.concatenate([r, scale * penalised * w]), np.vstack([Jac, scale * np.diag(penalised)])
            return r, Jac

        P = Xa.shape[0]
        r, Jac = residual_and_jacobian(w)
        cost = 0.5 * r @ r
        curve = [np.sqrt(np.mean(r[:P] ** 2))]
        eye = np.eye(w.size)
        for _ in range(self.epochs):
            A = Jac.T @ Jac
            step = np.linalg.solve(A + lam * (np.diag(np.diag(A)) + 1e-12 * eye), -Jac.T @ r)
            r_new, J_new = residual_and_jacobian(w + step)
            c_new = 0.5 * r_new @ r_new
            if np.isfinite(c_new) and c_new < cost:
                w, r, Jac, cost = w + step, r_new, J_new, c_new
                lam = max(lam / 3.0, 1e-12)
            else:
                lam *= 5.0
            curve.append(np.sqrt(np.mean(r[:P] ** 2)))
        return w.reshape(shape), np.array(curve)

    # ------------------------------------------------------------- predict
    @property
    def n_weights(self) -> int:
        """Number of trained weights (the paper's 252 for 6 networks of 6 units on 6 inputs)."""
        return int(self.weights_.size)

    def predict(self, q0) -> np.ndarray:
        """Joint corrections ``(..., m)`` (rad) at nominal joint values ``(..., n)``.

        One matrix product for all summing units of all networks: the input
        standardisation is folded into the weights (:meth:`folded_weights`),
        the encoded inputs are ``(n, P)`` rows, and the product over each
        network's ``K`` units is ``K - 1`` multiplications of ``(m, P)``
        blocks. The result equals the unit-by-unit evaluation of the
        definition (:meth:`predict_reference`) to rounding.
        """
        q0 = np.asarray(q0, dtype=float)
        batch, d = q0.shape[:-1], q0.shape[-1]
        A, c = self.folded_weights()
        S = self._encode_rows(q0.reshape(-1, d).T)  # (n, P)
        H = A @ S  # (K m, P), unit-major
        H += c[:, None]
        m = self.weights_.shape[0]
        y = H[:m].copy()
        for k in range(1, self.weights_.shape[1]):
            y *= H[k * m : (k + 1) * m]
        y *= self.output_scale_[:, None]
        return y.T.reshape(batch + (m,))

    def folded_weights(self):
        """``(A, c)``: all summing units as ``h = A s(q) + c`` on the raw encoding ``s(q)``.

        ``A`` is ``(K m, n)`` and ``c`` ``(K m,)``, row ``k m + i`` being unit
        ``k`` of network ``i``, with the standardisation
        ``x = (s - input_mean) / input_scale`` folded in.

        The fold is cached under the *contents* of ``weights_``,
        ``input_mean_`` and ``input_scale_`` (shape and bytes as float64,
        compared exactly, not a checksum), so editing them in place or
        replacing them is seen by the next call. Making and comparing that key
        costs ~1 µs, the fold ~10 µs: both ~0.1 % of :meth:`predict` on 10,000
        poses, but the fold is about half of a one-pose call. The returned
        arrays are read-only (they are the cache).
        """
        W = np.asarray(self.weights_, dtype=float)  # (m, K, n + 1)
        mean = np.asarray(self.input_mean_, dtype=float)
        scale = np.asarray(self.input_scale_, dtype=float)
        key = (W.shape, mean.shape, scale.shape, W.tobytes(), mean.tobytes(), scale.tobytes())
        if getattr(self, "_folded_key", None) != key:
            inner = W[:, :, :-1] / scale
            bias = W[:, :, -1] - inner @ mean
            m, K, d = inner.shape
            folded = (np.ascontiguousarray(inner.transpose(1, 0, 2).reshape(K * m, d)),
                      np.ascontiguousarray(bias.T.reshape(K * m)))
            for x in folded:
                x.flags.writeable = False
            self._folded = folded
            self._folded_key = key
        return self._folded

    def _encode_rows(self, Qt):
        """The raw encoding of joint values given as ``(n, P)`` rows."""
        if self.training == "lm":
            return self.encoder().raw_rows(Qt)
        S = np.sin(Qt)
        lin = self._linear()
        if lin.size:
            S[lin] = (Qt[lin] - self.input_centre_[lin, None]) / self.input_range_[lin, None]
        return S

    def predict_reference(self, q0) -> np.ndarray:
        """:meth:`predict` evaluated term by term from the definition (slow; for tests)."""
        q0 = np.asarray(q0, dtype=float)
        batch = q0.shape[:-1]
        Xa = self._inputs(q0.reshape(-1, q0.shape[-1]))
        y = np.stack([network_output(W, Xa) for W in self.weights_], axis=1) * self.output_scale_
        return y.reshape(batch + (self.weights_.shape[0],))

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.input_mean_.size)
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is a "not_finite" row, said in its status
            dq = self.predict(q0)
        return CompensationResult.build(self.name, q0, dq, np.full(q0.shape[:-1], "ok"), np.zeros(q0.shape[:-1], int))

    # ------------------------------------------------------------ save/load
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "hyper_parameters": {"hidden": self.hidden, "training": self.training, "epochs": self.epochs,
                                 "learning_rate": self.learning_rate, "seed": self.seed, "ridge": self.ridge},
            "encoding": "x_j = (s(q_j) - input_mean[j]) / input_scale[j] with s(q) = sin(q) for training 'lms' "
                        "and s(q) = sin(wrap(q - input_centre_rad[j]) / 2) for 'lm', wrap into (-pi, pi]; "
                        "for an input whose input_units[j] is 'mm' (a prismatic joint) s(q) = (q - "
                        "input_centre_rad[j]) / input_range_mm[j] under both, its centre in mm; "
                        "y_i = output_scale_rad[i] * prod_k (weights[i][k][:n] . x + weights[i][k][n]), "
                        "in mm for the correction of a prismatic joint",
            "input_units": list(getattr(self, "input_units_", None) or ("rad",) * self.input_mean_.size),
            "input_range_mm": np.asarray(getattr(self, "input_range_", np.ones(self.input_mean_.size))).tolist(),
            "input_centre_rad": self.input_centre_.tolist(),
            "input_mean": self.input_mean_.tolist(),
            "input_scale": self.input_scale_.tolist(),
            "output_scale_rad": self.output_scale_.tolist(),
            "weights": self.weights_.tolist(),
        }

    def save(self, path) -> None:
        """Write the trained networks as JSON (documented in ``encoding``), atomically."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> PiSigma:
        """Read networks written by :meth:`save`."""
        data = json.loads(Path(path).read_text())
        if data.get("format") != FORMAT:
            raise ValueError(f"{path}: not an invcal pi-sigma file (format {data.get('format')!r})")
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict) -> PiSigma:
        """Networks from the dict of :meth:`to_dict`, every key checked.

        Raises
        ------
        ValueError
            Naming the key that is missing, of the wrong kind or shape, not
            finite, or (scales) not positive.
        """
        if not isinstance(data, dict):
            raise ValueError("the network must be a JSON object")  # noqa: TRY004 (a malformed file, as every key check)
        hp = data.get("hyper_parameters")
        known = {"hidden", "training", "epochs", "learning_rate", "seed", "ridge"}
        if not isinstance(hp, dict) or set(hp) - known:
            extra = sorted(set(hp) - known) if isinstance(hp, dict) else []
            raise ValueError("key 'hyper_parameters': " + (f"unknown key {extra[0]!r}" if extra else
                                                            "missing or not an object"))
        if hp.get("training", "lms") not in ("lms", "lm"):
            raise ValueError(f"key 'hyper_parameters.training': 'lms' or 'lm', got {hp.get('training')!r}")
        W = _array(data, "weights", ndim=3)
        m, K, d1 = W.shape
        if K < 1 or d1 < 2 or m < 1:
            raise ValueError(f"key 'weights': shape {W.shape} is not (outputs, units, joints + 1)")
        if "hidden" in hp and hp["hidden"] != K:
            raise ValueError(f"key 'hyper_parameters.hidden': {hp['hidden']!r}, but 'weights' has {K} units")
        net = cls(**hp)
        units = data.get("input_units", ["rad"] * (d1 - 1))
        if not isinstance(units, list) or len(units) != d1 - 1 or any(u not in ("rad", "mm") for u in units):
            raise ValueError(f"key 'input_units': {d1 - 1} of 'rad', 'mm' expected, got {units!r}")
        net.input_units_ = tuple(units)
        net.input_range_ = (_array(data, "input_range_mm", shape=(d1 - 1,), positive=True) if "mm" in units
                            else np.ones(d1 - 1))
        net.input_centre_ = _array(data, "input_centre_rad", shape=(d1 - 1,))
        net.input_mean_ = _array(data, "input_mean", shape=(d1 - 1,))
        net.input_scale_ = _array(data, "input_scale", shape=(d1 - 1,), positive=True)
        net.output_scale_ = _array(data, "output_scale_rad", shape=(m,), positive=True)
        net.weights_ = W
        return net
