"""The re-encoding of joint values that the learned compensators share.

Each angle ``q_j`` (rad) becomes ``s_j = sin(wrap(q_j - c_j) / 2)``, with ``c_j``
the circular mean of its training values and ``wrap`` into ``(-π, π]``: one-to-one
over ±180° about ``c_j`` and the same for ``q_j`` and ``q_j ± 2π`` (where
``sin q_j`` is two-to-one wherever a joint's range crosses ±90°). A prismatic
joint (``joint_units`` ``"mm"``) has no period: ``s_j = (q_j - c_j) / h_j`` with
``c_j`` the midpoint and ``h_j`` half of its training range (mm), so its training
values lie in ``[-1, 1]``. Then every ``s_j`` is standardised to zero mean and
unit variance over the training set: ``x_j = (s_j - m_j) / σ_j`` (``σ_j = 1`` for
a constant input).

This is the input encoding of ``PiSigma(training="lm")``
(:mod:`invcal.compensate.pisigma`, which evaluates it through
:class:`JointEncoder` and keeps its numbers in its own saved format), of
``PolynomialCompensator(inputs="reencoded")`` and of the scikit-learn
baselines (:mod:`invcal.compensate.regression`).
"""

from __future__ import annotations

import numpy as np

JOINT_UNITS = ("rad", "mm")


def wrap_angle(v) -> np.ndarray:
    """Angles ``v`` (rad) wrapped into ``(-π, π]``: ``v - 2π ceil((v - π) / 2π)``."""
    v = np.asarray(v, dtype=float)
    k = np.ceil((v - np.pi) * (0.5 / np.pi))
    k *= 2.0 * np.pi
    return v - k


def circular_mean(q) -> np.ndarray:
    """Circular mean (rad) of each column of ``q`` ``(P, n)`` (rad): ``atan2(mean sin, mean cos)``, ``(n,)``."""
    q = np.asarray(q, dtype=float)
    return np.arctan2(np.sin(q).mean(axis=0), np.cos(q).mean(axis=0))


def linear_range(q):
    """``(centre, half_range)`` ``(n,)`` of each column of ``q`` ``(P, n)`` (mm): the midpoint and half of the
    range ``max - min``, 1 where a column is constant."""
    q = np.asarray(q, dtype=float)
    lo, hi = q.min(axis=0), q.max(axis=0)
    return 0.5 * (lo + hi), np.where(hi > lo, 0.5 * (hi - lo), 1.0)


def check_joint_units(joint_units, n) -> tuple:
    """``joint_units`` as a tuple of ``n`` of ``"rad"``, ``"mm"`` (``None``: all ``"rad"``), else ``ValueError``."""
    units = ("rad",) * n if joint_units is None else tuple(joint_units)
    if len(units) != n or any(u not in JOINT_UNITS for u in units):
        raise ValueError(f"joint_units must be {n} of 'rad', 'mm', got {units}")
    return units


class JointEncoder:
    """Half-angle sines (rad joints) or the training range onto [-1, 1] (mm joints), then standardised.

    Follows scikit-learn's contract: no hyper-parameters, :meth:`fit` learns and returns ``self``, learned
    attributes end in ``_``. The formula is the module docstring's.

    Attributes
    ----------
    units_ : tuple of str, length n
        ``"rad"`` or ``"mm"`` per joint.
    prismatic_ : ndarray of bool, shape (n,)
        The joints encoded linearly (``"mm"``).
    centre_ : ndarray, shape (n,)
        ``c_j``: the circular mean of a revolute joint's training values (rad), the midpoint of a prismatic
        joint's training range (mm).
    half_range_ : ndarray, shape (n,)
        ``h_j``: half the training range of a prismatic joint (mm); 1 for a revolute joint.
    mean_, scale_ : ndarray, shape (n,)
        ``m_j``, ``σ_j``: mean and standard deviation of the raw encoding ``s_j`` over the training set
        (dimensionless); ``σ_j = 1`` where ``s_j`` is constant.
    n_features_in_ : int
        ``n``.

    Examples
    --------
    >>> enc = JointEncoder().fit(q_train)          # q_train (P, n), rad   # doctest: +SKIP
    >>> x = enc.transform(q)   # (..., n): zero mean, unit variance on q_train   # doctest: +SKIP
    """

    def fit(self, q0, joint_units=None) -> JointEncoder:
        """Learn the centres, ranges and standardisation from training joint values.

        Parameters
        ----------
        q0 : array_like, shape (P, n)
            Training joint values (rad; mm for a prismatic joint), ``P >= 1``.
        joint_units : sequence of str, optional
            ``"rad"`` or ``"mm"`` per joint (a robot's ``joint_units``); default all ``"rad"``.

        Returns
        -------
        self
        """
        q0 = np.asarray(q0, dtype=float)
        if q0.ndim != 2 or q0.shape[0] < 1 or q0.shape[1] < 1:
            raise ValueError(f"q0 must have shape (P, n) with P, n >= 1, got {q0.shape}")
        if not np.all(np.isfinite(q0)):
            raise ValueError("q0 must be finite")
        n = q0.shape[1]
        self.units_ = check_joint_units(joint_units, n)
        self.prismatic_ = np.array([u == "mm" for u in self.units_])
        self.n_features_in_ = n
        self.centre_ = circular_mean(q0)
        self.half_range_ = np.ones(n)
        lin = np.flatnonzero(self.prismatic_)
        if lin.size:  # lengths: linear, the training range onto [-1, 1]
            self.centre_[lin], self.half_range_[lin] = linear_range(q0[:, lin])
        self.mean_, self.scale_ = np.zeros(n), np.ones(n)
        S = self.raw(q0)
        self.mean_ = S.mean(axis=0)
        self.scale_ = np.where(S.std(axis=0) > 0, S.std(axis=0), 1.0)
        return self

    @classmethod
    def from_parameters(cls, units, centre, half_range, mean, scale) -> JointEncoder:
        """An encoder with the given learned attributes (the arrays themselves, not copies; ``(n,)`` each)."""
        enc = cls()
        enc.units_ = tuple(units)
        enc.prismatic_ = np.array([u == "mm" for u in enc.units_], dtype=bool)
        enc.centre_, enc.half_range_, enc.mean_, enc.scale_ = centre, half_range, mean, scale
        enc.n_features_in_ = len(enc.units_)
        return enc

    def _check(self, q):
        q = np.asarray(q, dtype=float)
        if q.ndim < 1 or q.shape[-1] != self.n_features_in_:
            raise ValueError(f"q must have shape (..., {self.n_features_in_}), got {q.shape}")
        return q

    def raw(self, q) -> np.ndarray:
        """The raw encoding ``s(q)`` ``(..., n)`` (before standardisation) of joint values ``q`` ``(..., n)``."""
        q = self._check(q)
        # wrap q - c into (-π, π] first, so that q and q ± 2π (the same joint position) encode alike
        S = np.sin(0.5 * wrap_angle(q - self.centre_))
        lin = np.flatnonzero(self.prismatic_)
        if lin.size:
            S[..., lin] = (q[..., lin] - self.centre_[lin]) / self.half_range_[lin]
        return S

    def raw_rows(self, Qt) -> np.ndarray:
        """:meth:`raw` of joint values given as rows, ``Qt`` ``(n, P)`` → ``(n, P)`` (the same numbers, the
        layout a one-matrix-product evaluation wants)."""
        Qt = np.asarray(Qt, dtype=float)
        if Qt.ndim != 2 or Qt.shape[0] != self.n_features_in_:
            raise ValueError(f"Qt must have shape ({self.n_features_in_}, P), got {Qt.shape}")
        u = wrap_angle(Qt - self.centre_[:, None])
        u *= 0.5
        S = np.sin(u, out=u)
        lin = np.flatnonzero(self.prismatic_)
        if lin.size:
            S[lin] = (Qt[lin] - self.centre_[lin, None]) / self.half_range_[lin, None]
        return S

    def transform(self, q) -> np.ndarray:
        """The standardised encoding ``x`` ``(..., n)`` (dimensionless) of joint values ``q`` ``(..., n)``
        (rad; mm for a prismatic joint)."""
        return (self.raw(q) - self.mean_) / self.scale_

    def fit_transform(self, q0, joint_units=None) -> np.ndarray:
        """:meth:`fit`, then :meth:`transform` of the same ``q0`` ``(P, n)``."""
        return self.fit(q0, joint_units).transform(q0)
