"""Identifiability of D-H errors from a set of measured configurations.

The stacked, weighted identification Jacobian ``A`` (``6 M x 4 n``: rows
``Q^(1/2) G(q_l)``, :meth:`invcal.DHRobot.identification_jacobian`) decides
which parameter errors the measurements determine. Its columns mix mm/mm and
mm/rad, so every number here is computed on ``A`` with each column scaled to
unit length (the usual normalisation, e.g. Hollerbach & Wampler 1996), which
makes the numbers independent of the units.

Observability indices of the scaled singular values ``σ_1 >= ... >= σ_L``
(``L`` parameters, ``m`` configurations):

* ``O1 = (σ_1 σ_2 ... σ_L)^(1/L) / sqrt(m)`` (Borm & Menq 1991);
* ``O2 = σ_L / σ_1``, the inverse condition number (Driels & Pathre 1990);
* ``O3 = σ_L``, the minimum singular value (Nahvi, Hollerbach & Hayward 1994);
* ``O4 = σ_L^2 / σ_1``, the noise amplification index (Nahvi & Hollerbach 1996).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import qr

#: Singular values below this fraction of the largest count as zero: exact
#: redundancies come out at ~1e-16 relative, weakly identifiable parameters
#: of real robots at 1e-5 and above.
RANK_TOL = 1e-10


def weighted_stack(robot, q, weights_diag, frames=False) -> np.ndarray:
    """``(6 M, 4 n [+ 12])`` stack of ``Q^(1/2) G(q_l)`` over the rows of ``q`` ``(M, n)``."""
    G = robot.identification_jacobian(np.asarray(q, float), frames=frames)  # (M, 6, 4n [+12])
    G = G * np.sqrt(np.asarray(weights_diag, float))[:, None]
    return G.reshape(-1, G.shape[-1])


@dataclass(frozen=True)
class Identifiability:
    """SVD and observability summary of a set of parameters.

    Attributes
    ----------
    names : list of str
        The parameters considered (the free ones), layout order.
    singular_values : ndarray
        Of the column-scaled stacked Jacobian, descending.
    rank : int
    condition_number : float
        ``σ_1 / σ_L`` (``inf`` when rank deficient).
    O1, O2, O3, O4 : float
        Observability indices (module docstring).
    null_space : list of str
        Unidentifiable combinations, one per zero singular value, e.g.
        ``"0.707 dd2_mm - 0.707 dd3_mm"`` (coefficients of the scaled
        parameters, terms below 0.05 omitted).
    reduced : ndarray of bool
        Over ``names``: an identifiable subset of ``rank`` parameters, chosen
        by QR with column pivoting (the columns QR picks first are kept).
    absorbed : list of str
        For each parameter left out of ``reduced``, the kept parameters that
        do what it does: ``"dd1_mm = +1 dbase_z_mm"`` says that a Δd1 moves
        every measured quantity exactly as the same Δbase_z would (column
        ``j`` of ``A`` as a combination of the kept columns, in the
        parameters' own units; terms contributing under 5 % omitted).
    """

    names: list
    singular_values: np.ndarray
    rank: int
    condition_number: float
    O1: float
    O2: float
    O3: float
    O4: float
    null_space: list = field(default_factory=list)
    reduced: np.ndarray = None
    absorbed: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "parameters": len(self.names),
            "rank": self.rank,
            "condition_number": self.condition_number,
            "O1": self.O1, "O2": self.O2, "O3": self.O3, "O4": self.O4,
            "unidentifiable": self.null_space,
            "dropped_by_qr": [n for n, keep in zip(self.names, self.reduced) if not keep],
            "absorbed": self.absorbed,
        }


def analyse(A, names, configurations: int) -> Identifiability:
    """Identifiability of the columns of ``A`` (already weighted), named ``names``."""
    norms = np.linalg.norm(A, axis=0)
    if np.any(norms == 0):
        zero = [n for n, v in zip(names, norms) if v == 0]
        raise ValueError(f"parameters with no effect on any measured pose: {', '.join(zero)}")
    As = A / norms
    _, s, Vt = np.linalg.svd(As, full_matrices=False)
    rank = int(np.sum(s > RANK_TOL * s[0]))
    L = s.size
    cond = s[0] / s[-1] if s[-1] > RANK_TOL * s[0] else np.inf
    with np.errstate(divide="ignore"):
        O1 = float(np.exp(np.mean(np.log(s)))) / np.sqrt(configurations)
    null = []
    for v in Vt[rank:]:  # unit vectors; sign fixed so the largest coefficient is positive
        v = v if v[np.argmax(np.abs(v))] > 0 else -v
        terms = [(c, n) for c, n in zip(v, names) if abs(c) >= 0.05]
        null.append(" ".join(f"{'-' if c < 0 else '+'} {abs(c):.3f} {n}" for c, n in terms).lstrip("+ "))
    _, _, piv = qr(As, mode="economic", pivoting=True)
    reduced = np.zeros(L, dtype=bool)
    reduced[piv[:rank]] = True
    kept = np.flatnonzero(reduced)
    absorbed = []
    for j in np.flatnonzero(~reduced):
        c = np.linalg.lstsq(A[:, kept], A[:, j], rcond=None)[0]
        share = np.abs(c) * norms[kept] / norms[j]  # each term's part of the column, scale-free
        terms = [f"{c[k]:+.4g} {names[kept[k]]}" for k in np.argsort(-share) if share[k] >= 0.05]
        absorbed.append(f"{names[j]} = {' '.join(terms) or '0'}")
    return Identifiability(list(names), s, rank, float(cond), float(O1), float(s[-1] / s[0]), float(s[-1]),
                           float(s[-1] ** 2 / s[0]), null, reduced, absorbed)


def identifiability(robot, q, weights_diag, free=None, frames=False) -> Identifiability:
    """Identifiability of ``robot``'s D-H errors from configurations ``q`` ``(M, n)``.

    Parameters
    ----------
    robot : DHRobot
        Evaluated at its own parameters (the nominal before identification,
        the identified robot after).
    q : array_like, shape (M, n)
        Measured configurations (rad).
    weights_diag : array_like, shape (6,)
        The diagonal of ``Q`` (:class:`invcal.identify.identification.PoseWeights`).
    free : array_like of bool, shape (4 n,) or (4 n + 12,), optional
        Parameters to consider; all by default.
    frames : bool
        Include the 12 base and tool errors.
    """
    A = weighted_stack(robot, q, weights_diag, frames)
    names = robot.error_names(frames)
    if free is not None:
        free = np.asarray(free, dtype=bool)
        A = A[:, free]
        names = [n for n, f in zip(names, free) if f]
    return analyse(A, names, np.asarray(q).shape[0])


@dataclass(frozen=True)
class Selection:
    """What :func:`select_free` chose, and why.

    Attributes
    ----------
    free : ndarray of bool, shape (4 n [+ 12],)
        The parameters to identify.
    info : Identifiability
        The analysis of the allowed parameters that have an effect.
    no_effect : list of str
        Allowed parameters that move no measured quantity at all.
    dropped : list of str
        Allowed parameters left out: ``no_effect`` and those QR drops
        because a combination of the others does what they do (``info.null_space``).
    """

    free: np.ndarray
    info: Identifiability
    no_effect: list
    dropped: list


def select_free(robot, q, weights_diag, frames=False, allowed=None) -> Selection:
    """The identifiable subset of ``allowed`` parameters, with the redundancies named.

    Parameters with no effect on the weighted measurements (a tool's rotation
    when only a point is measured, say) are left out first; of the rest, QR
    with column pivoting keeps a full-rank subset and the null space of the
    whole names the combinations the data cannot separate (e.g.
    ``0.707 dd1_mm - 0.707 dbase_z_mm``: the base's height and the first
    link's offset).
    """
    A = weighted_stack(robot, q, weights_diag, frames)
    names = robot.error_names(frames)
    allowed = np.ones(A.shape[1], dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool).copy()
    norms = np.linalg.norm(A, axis=0)
    scale = norms.max() if norms.size else 0.0
    effect = norms > RANK_TOL * scale
    no_effect = [n for n, a, e in zip(names, allowed, effect) if a and not e]
    use = allowed & effect
    info = analyse(A[:, use], [n for n, u in zip(names, use) if u], np.asarray(q).shape[0])
    free = np.zeros(A.shape[1], dtype=bool)
    free[np.flatnonzero(use)[info.reduced]] = True
    dropped = [n for n, a, f in zip(names, allowed, free) if a and not f]
    return Selection(free, info, no_effect, dropped)
