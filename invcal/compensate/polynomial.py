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
"""

from __future__ import annotations

import itertools

import numpy as np

from .base import CompensationResult, Compensator, check_inputs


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
    groups : sequence of sequences of int, optional
        Each group: the 0-based joints whose corrections are fitted, from the
        inputs of the same joints. Default (``None``): ``((0, 1, 2), (3, 4, 5))``
        for six joints, consecutive groups of three for other counts.

    Attributes
    ----------
    coefficients_ : list of ndarray, one ``(terms, len(group))`` per group
    groups_ : tuple of tuples of int
        The groups fitted.
    input_mean_, input_scale_ : ndarray, shape (n,)
    prismatic_ : ndarray of bool, shape (n,)
        Inputs taken as their values (mm), not their sines.
    """

    name = "polynomial"

    def __init__(self, order=6, groups=None):
        self.order = order
        self.groups = groups

    def _encode(self, q):
        q = np.asarray(q, dtype=float)
        prismatic = getattr(self, "prismatic_", None)
        if prismatic is None or not prismatic.any():
            return np.sin(q)
        return np.where(prismatic, q, np.sin(q))

    def _features(self, q, group):
        X = (self._encode(q)[:, list(group)] - self.input_mean_[list(group)]) / self.input_scale_[list(group)]
        return monomials(X, self.order)

    def fit(self, q0, dq, joint_units=None) -> "PolynomialCompensator":
        """Fit on nominal joints ``q0`` ``(P, n)`` and corrections ``dq`` ``(P, n)``; ``joint_units`` as a robot's."""
        q0, dq = np.asarray(q0, dtype=float), np.asarray(dq, dtype=float)
        n = q0.shape[1]
        units = ("rad",) * n if joint_units is None else tuple(joint_units)
        if len(units) != n or any(u not in ("rad", "mm") for u in units):
            raise ValueError(f"joint_units must be {n} of 'rad', 'mm', got {units}")
        groups = self.groups
        if groups is None:
            groups = ((0, 1, 2), (3, 4, 5)) if n == 6 else tuple(tuple(range(k, min(k + 3, n)))
                                                                  for k in range(0, n, 3))
        groups = tuple(tuple(int(j) for j in g) for g in groups)
        flat = [j for g in groups for j in g]
        if any(not 0 <= j < n for j in flat) or len(set(flat)) != len(flat):
            raise ValueError(f"groups must be disjoint sets of joints 0 ... {n - 1}, got {groups}")
        self.groups_ = groups
        self.prismatic_ = np.array([u == "mm" for u in units])
        X = self._encode(q0)
        self.input_mean_ = X.mean(axis=0)
        self.input_scale_ = np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
        self.coefficients_ = [np.linalg.lstsq(self._features(q0, g), dq[:, list(g)], rcond=None)[0]
                              for g in groups]
        self.n_ = n
        return self

    def predict(self, q0) -> np.ndarray:
        q0 = np.asarray(q0, dtype=float)
        flat = q0.reshape(-1, q0.shape[-1])
        out = np.zeros(flat.shape)
        for g, coef in zip(self.groups_, self.coefficients_):
            out[:, list(g)] = self._features(flat, g) @ coef
        return out.reshape(q0.shape)

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.n_)
        return CompensationResult.build(self.name, q0, self.predict(q0), np.full(q0.shape[:-1], "ok"),
                                        np.zeros(q0.shape[:-1], int))
