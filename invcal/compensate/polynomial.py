"""Shamma & Whitney's non-parametric calibration: least-squares polynomials of the joint angles.

The reference the pi-sigma network is measured against: the same inputs
(``x_j = sin(q_j)``), the same order (6), fitted by linear least squares.
Following Shamma & Whitney (1987), the six-joint problem is split in two
three-variable fits: the corrections of the major joints 1-3 as polynomials
of ``(x_1, x_2, x_3)`` and those of the minor joints 4-6 as polynomials of
``(x_4, x_5, x_6)``, each with every monomial of total degree up to 6
(84 terms). Inputs are standardised on the training set so that the
monomials are well scaled; the least-squares problem is solved by SVD
(``numpy.linalg.lstsq``).

Other robots (a :class:`~invcal.model.chain.SerialChain`): the default
split is the same idea for ``n`` joints, consecutive groups of three
(``(0, 1, 2), (3, 4, 5), (6, 7)`` for eight joints), so that every joint's
correction is fitted; a prismatic joint (``joint_units`` ``"mm"``) enters as
its value in mm rather than its sine (a length has no period), standardised
like the others, and its correction is in mm.

Beyond Shamma & Whitney, for the study of learned compensators:

* ``groups="all"``: one group, every joint's correction a polynomial of every
  joint (``C(n + order, order)`` terms: 84 for order 3 on six joints, 210 for
  order 4);
* ``inputs="reencoded"``: the shared one-to-one re-encoding of
  :mod:`invcal.compensate.encoding` (half-angle sines about the circular mean,
  standardised) instead of ``sin q``, which is two-to-one where a joint's
  range crosses ±90°;
* ``ridge``: ``ridge * P * |c|^2`` added to each output's sum of squared
  errors (``P`` training poses; ``c`` the coefficients of every monomial of the
  standardised inputs, not that of the constant), the same per-pose scaling as
  :class:`~invcal.compensate.pisigma.PiSigma`'s ``ridge``. The monomials are
  those of the *standardised inputs*, not themselves rescaled, so a
  high-degree term with a large spread is penalised less per unit of its
  contribution. Solved as the augmented least-squares problem
  ``[F; sqrt(ridge P) D] c = [y; 0]`` (SVD, ``numpy.linalg.lstsq``; never the
  normal equations), ``D`` the identity without the constant's row.

The defaults (``inputs="sin"``, ``ridge=0``, the two groups) are the
original method, number for number. The real-time path
(:mod:`invcal.compensate.realtime`) has the ``"sin"`` form only: a
``"reencoded"`` fit keeps its standardisation in ``encoder_`` and has no
``input_mean_`` / ``input_scale_``, so that path refuses it
(``AttributeError``) rather than evaluating ``sin q``.
"""

from __future__ import annotations

import itertools

import numpy as np

from .base import CompensationResult, Compensator, check_inputs
from .encoding import JointEncoder, check_joint_units

INPUTS = ("sin", "reencoded")


def monomial_terms(k, order):
    """The monomials of ``k`` variables of total degree ``<= order``, each as the tuple of its
    variables' indices (with repetition; ``()`` the constant), in the order of :func:`monomials`."""
    return [()] + [combo for degree in range(1, order + 1)
                   for combo in itertools.combinations_with_replacement(range(k), degree)]


def monomials(X, order):
    """All monomials of the columns of ``X`` ``(P, k)`` of total degree ``<= order``: ``(P, terms)``."""
    return np.stack([np.prod(X[:, list(term)], axis=1) for term in monomial_terms(X.shape[1], order)], axis=1)


class PolynomialCompensator(Compensator):
    """Least-squares polynomial joint corrections (Shamma & Whitney's method).

    Parameters
    ----------
    order : int
        Total degree (the pi-sigma network's order: 6).
    groups : "all" or sequence of sequences of int, optional
        Each group: the 0-based joints whose corrections are fitted, from the
        inputs of the same joints. Default (``None``): ``((0, 1, 2), (3, 4, 5))``
        for six joints, consecutive groups of three for other counts;
        ``"all"``: one group of every joint.
    inputs : {"sin", "reencoded"}
        ``"sin"`` (default, Shamma & Whitney's): ``sin q`` (a prismatic joint's
        value in mm), standardised; ``"reencoded"``: the shared encoding of
        :class:`~invcal.compensate.encoding.JointEncoder` (already standardised).
    ridge : float
        ``>= 0``: ``ridge * P * |c|^2`` added to each output's squared error,
        ``c`` every coefficient but the constant's (module docstring); 0 (default):
        plain least squares.

    Attributes
    ----------
    coefficients_ : list of ndarray, one ``(terms, len(group))`` per group
        In rad (mm for a prismatic joint's correction) per unit of the monomial, in the order of
        :func:`monomial_terms`.
    groups_ : tuple of tuples of int
        The groups fitted.
    input_mean_, input_scale_ : ndarray, shape (n,)
        ``inputs="sin"`` only: the standardisation of the encoded inputs.
    encoder_ : JointEncoder or None
        ``inputs="reencoded"`` only (else ``None``): the fitted encoding.
    prismatic_ : ndarray of bool, shape (n,)
        Inputs taken as their values (mm), not their sines.
    n_ : int
        Number of joints.
    """

    name = "polynomial"

    def __init__(self, order=6, groups=None, inputs="sin", ridge=0.0):
        self.order = order
        self.groups = groups
        self.inputs = inputs
        self.ridge = ridge

    def _encode(self, q):
        q = np.asarray(q, dtype=float)
        prismatic = getattr(self, "prismatic_", None)
        if prismatic is None or not prismatic.any():
            return np.sin(q)
        return np.where(prismatic, q, np.sin(q))

    def _features(self, q, group):
        if getattr(self, "encoder_", None) is not None:
            return monomials(self.encoder_.transform(q)[:, list(group)], self.order)
        X = (self._encode(q)[:, list(group)] - self.input_mean_[list(group)]) / self.input_scale_[list(group)]
        return monomials(X, self.order)

    def _solve(self, F, Y):
        """Coefficients ``(terms, k)`` of features ``F`` ``(P, terms)`` for targets ``Y`` ``(P, k)``."""
        if self.ridge == 0:
            return np.linalg.lstsq(F, Y, rcond=None)[0]
        D = np.sqrt(self.ridge * F.shape[0]) * np.eye(F.shape[1])[1:]  # every term but the constant (term 0)
        return np.linalg.lstsq(np.vstack([F, D]), np.vstack([Y, np.zeros((D.shape[0], Y.shape[1]))]),
                               rcond=None)[0]

    def fit(self, q0, dq, joint_units=None) -> PolynomialCompensator:
        """Fit on nominal joints ``q0`` ``(P, n)`` and corrections ``dq`` ``(P, n)``.

        Parameters
        ----------
        q0 : array_like, shape (P, n)
            Nominal joint values (rad; mm for a prismatic joint).
        dq : array_like, shape (P, n)
            Target corrections (rad; mm for a prismatic joint).
        joint_units : sequence of str, optional
            ``"rad"`` or ``"mm"`` per joint, as a robot's; default all ``"rad"``.

        Returns
        -------
        self

        Raises
        ------
        ValueError
            For shapes other than ``(P, n)`` twice, unknown ``inputs``, a negative ``ridge``, groups that are
            not disjoint sets of joints, or bad ``joint_units``.
        """
        q0, dq = np.asarray(q0, dtype=float), np.asarray(dq, dtype=float)
        if q0.ndim != 2 or dq.shape != q0.shape:
            raise ValueError(f"need q0 (P, n) and dq (P, n) of the same shape, got {q0.shape} and {dq.shape}")
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs must be one of {INPUTS}, got {self.inputs!r}")
        if not (np.isfinite(self.ridge) and self.ridge >= 0):
            raise ValueError(f"ridge must be finite and >= 0, got {self.ridge!r}")
        n = q0.shape[1]
        units = check_joint_units(joint_units, n)
        groups = self.groups
        if isinstance(groups, str):
            if groups != "all":
                raise ValueError(f"groups must be 'all', None or a sequence of joint groups, got {groups!r}")
            groups = (tuple(range(n)),)
        elif groups is None:
            groups = ((0, 1, 2), (3, 4, 5)) if n == 6 else tuple(tuple(range(k, min(k + 3, n)))
                                                                  for k in range(0, n, 3))
        groups = tuple(tuple(int(j) for j in g) for g in groups)
        flat = [j for g in groups for j in g]
        if any(not 0 <= j < n for j in flat) or len(set(flat)) != len(flat):
            raise ValueError(f"groups must be disjoint sets of joints 0 ... {n - 1}, got {groups}")
        self.groups_ = groups
        self.prismatic_ = np.array([u == "mm" for u in units])
        if self.inputs == "reencoded":
            for name in ("input_mean_", "input_scale_"):  # a refit from "sin": the sin form's arrays go
                self.__dict__.pop(name, None)
            self.encoder_ = JointEncoder().fit(q0, units)
        else:
            self.encoder_ = None
            X = self._encode(q0)
            self.input_mean_ = X.mean(axis=0)
            self.input_scale_ = np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
        self.coefficients_ = [self._solve(self._features(q0, g), dq[:, list(g)]) for g in groups]
        self.n_ = n
        return self

    def predict(self, q0) -> np.ndarray:
        """Joint corrections ``(..., n)`` (rad; mm for a prismatic joint) at nominal joints ``q0`` ``(..., n)``."""
        q0 = np.asarray(q0, dtype=float)
        if q0.ndim < 1 or q0.shape[-1] != self.n_:
            raise ValueError(f"q0 must have shape (..., {self.n_}), got {q0.shape}")
        flat = q0.reshape(-1, q0.shape[-1])
        out = np.zeros(flat.shape)
        for g, coef in zip(self.groups_, self.coefficients_):
            out[:, list(g)] = self._features(flat, g) @ coef
        return out.reshape(q0.shape)

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.n_)
        return CompensationResult.build(self.name, q0, self.predict(q0), np.full(q0.shape[:-1], "ok"),
                                        np.zeros(q0.shape[:-1], int))
