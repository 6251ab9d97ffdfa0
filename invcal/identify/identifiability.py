"""Identifiability of D-H errors from a set of measured configurations, and which parameters to identify.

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

**The convention for redundant parameters** (:func:`select_free`). Where
several parameters do the same thing (the base's ``z`` and ``Δd1``, the
base's yaw and ``Δθ1``, the tool frame or point and the last link's
parameters; ``Δd2`` and ``Δd3`` of parallel axes), the one that comes
*later* in a fixed priority order is held at nominal (zero error): first
the base frame's six errors, then the tool's (six for a frame, three for a
point), then the D-H errors link by link from the base, each link in the
layout order ``(Δa, Δd or Δβ, Δα, Δθ)``. A candidate is kept if its unit
column is not, to a relative ``RANK_TOL``, a combination of the columns
kept before it (a Gram-Schmidt sweep in that order, not QR's pivoting, so
the choice does not depend on the row order or the noise). With the base
and tool identified this holds ``Δd1``, ``Δθ1`` and the last link's four
errors at nominal: the identified base is the frame in which the nominal
first link is exact, the identified tool is expressed in the nominal last
link's frame. The choice is made on the redundancy structure alone, from
configurations spread over the joint limits (:func:`generic_configurations`),
and the measurements are then required to determine the chosen set.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Relative rank tolerance, on the column-scaled stacked Jacobian: a singular
#: value below ``RANK_TOL`` times the largest counts as zero, and so does a
#: unit column whose part orthogonal to the columns kept before it is shorter
#: than ``RANK_TOL``. Exact redundancies come out at 1e-17 to 1e-14 (rounding),
#: the weakest genuinely identifiable parameters of the Puma 560 in the paper's
#: small calibration area at 1e-2 (the tracker's Δθ5, Δα5): 1e-8 sits six
#: orders of magnitude above the one and six below the other, so neither noise
#: nor row order nor the platform's rounding can move a parameter across it.
RANK_TOL = 1e-8
#: A parameter "has no effect" when its column, per variable scale (1 mm or
#: 1 mrad), is shorter than this fraction of the longest such column: a tool's
#: rotation when only a point is measured comes out at exactly 0, every real
#: parameter of an arm at 1e-3 and more.
EFFECT_TOL = 1e-8
#: Variable scales: a scaled variable of 1 is 1 mm or 1 mrad (the scales of
#: the solver's variables, of "moved by more than 5 scales", and of ``EFFECT_TOL``).
LENGTH_SCALE_MM = 1.0
ANGLE_SCALE_RAD = 1e-3
#: A joint whose commanded values spread (max - min) less than this fraction
#: of its range (limits, at most one turn) is "not excited": the parameters
#: only its motion tells apart from its neighbours' enter the data through
#: columns that differ from the neighbours' by about the spread (rad), so
#: below 1e-3 of the range their noise amplification is 1e3 and more times
#: the others' (µm of noise become mm of parameter), while any calibration
#: moves every joint over a good part of its range (the paper's area: the
#: least-moved Puma joint spans 0.47 rad, 8 % of its range).
UNEXCITED_FRACTION = 1e-3
#: ... and never less than this (rad): the jitter of an encoder reading of a joint held still.
UNEXCITED_FLOOR_RAD = 1e-6
#: The travel (mm) that stands in for "one turn" of a prismatic joint: the range of an unlimited one in
#: :func:`generic_configurations`, and the most of its range :func:`unexcited_joints` compares a spread with.
PRISMATIC_SPAN_MM = 1000.0


def parameter_scales(robot, frames=False) -> np.ndarray:
    """Variable scale per error entry: :data:`LENGTH_SCALE_MM` for lengths, :data:`ANGLE_SCALE_RAD` for angles."""
    return np.where(robot.error_is_length(frames), LENGTH_SCALE_MM, ANGLE_SCALE_RAD)


def measurable_errors(robot, frames=False, tool_point=False, markers=False) -> np.ndarray:
    """Bool over ``robot.error_names(frames)``: the errors a measurement can move at all.

    All of them, except, with ``frames`` and a measured tool *point* (no
    markers), the tool's three rotation errors: a point has no orientation.
    """
    allowed = np.ones(len(robot.error_names(frames)), dtype=bool)
    if frames and tool_point and not markers:
        m = robot.n_kinematic
        allowed[m + 9 : m + 12] = False
    return allowed


def weighted_stack(robot, q, weights_diag, frames=False, marker=None) -> np.ndarray:
    """``(6 M, p)`` stack of ``Q^(1/2) G(q_l)`` over the rows of ``q`` ``(M, n)``.

    ``marker`` ``(M,)``: the marker each row measures, on a chain with markers.
    """
    q = np.asarray(q, float)
    if marker is None:
        G = robot.identification_jacobian(q, frames=frames)  # (M, 6, p)
    else:
        G = robot.identification_jacobian(q, frames=frames, marker=marker)
    G = G * np.sqrt(np.asarray(weights_diag, float))[:, None]
    return G.reshape(-1, G.shape[-1])


def measured_stack(robot, q, weights_diag, frames=False, marker=None, free=None) -> np.ndarray:
    """``(M m, p)`` weighted identification Jacobian of the free errors, measured rows only.

    :func:`weighted_stack` with the rows of the unmeasured coordinates
    (``weights_diag == 0``; ``m`` the measured ones per configuration) and
    the columns of the held errors (``free`` False) left out. The one
    building block of the information matrix ``Jᵀ J`` for identification
    (:func:`invcal.identify.identification.posterior`) and for planning
    (:func:`invcal.identify.design.information_matrices`); rows stay in
    configuration order, ``m`` consecutive rows per configuration.
    """
    w = np.asarray(weights_diag, float)
    A = weighted_stack(robot, q, w, frames, marker)
    rows = np.tile(w > 0, np.asarray(q).shape[0])
    return A[rows] if free is None else A[rows][:, np.asarray(free, bool)]


#: Configurations per block of :func:`measured_factor` (bounds its temporaries to one block's Jacobian).
FACTOR_CHUNK = 5_000


def measured_factor(robot, q, weights_diag, frames=False, marker=None, free=None, row_weights=None) -> np.ndarray:
    """``(r, p)`` upper-triangular ``R`` with ``Rᵀ R = Aᵀ A``, ``A`` the :func:`measured_stack`.

    ``A = Q R`` (QR), so ``R`` has ``A``'s singular values, right singular
    vectors, column norms and column inner products: every number
    :func:`analyse` computes comes out the same on ``R`` as on ``A``, from
    ``p`` rows instead of ``m M``. Built block by block (:data:`FACTOR_CHUNK`
    configurations: the QR of ``[R; A_block]``), so ``A`` is never stored whole;
    QR, not ``Aᵀ A``, so the singular values keep their relative accuracy down
    to :data:`RANK_TOL` (``Aᵀ A``'s would square the condition number).

    Parameters
    ----------
    robot, q, weights_diag, frames, marker, free
        As :func:`measured_stack`.
    row_weights : array_like, shape (M,), optional
        A weight per configuration (its rows of ``A`` scaled by the square root).

    Returns
    -------
    ndarray, shape (p, p)
        Zero rows below the ``m M`` of ``A`` when there are fewer: the same
        ``p`` singular values (zeros among them) and null space as ``A``.
    """
    q = np.asarray(q, float)
    m = int(np.sum(np.asarray(weights_diag, float) > 0))
    R = None
    for start in range(0, q.shape[0], FACTOR_CHUNK):
        part = slice(start, min(q.shape[0], start + FACTOR_CHUNK))
        A = measured_stack(robot, q[part], weights_diag, frames, None if marker is None else np.asarray(marker)[part],
                           free)
        if row_weights is not None:
            A = A * np.repeat(np.sqrt(np.asarray(row_weights, float)[part]), m)[:, None]
        R = np.linalg.qr(A if R is None else np.vstack([R, A]), mode="r")
    p = len(robot.error_names(frames)) if free is None else int(np.sum(free))
    R = np.zeros((0, p)) if R is None else R
    # fewer rows than parameters: zero rows below, so the SVD still has p values (zeros among them)
    return np.vstack([R, np.zeros((p - R.shape[0], p))]) if R.shape[0] < p else R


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
        Over ``names``: an identifiable subset, chosen by the convention of
        the module docstring (base, tool, then link by link; each kept unless
        a combination of those kept before it) unless given.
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
            "held_at_nominal": [n for n, keep in zip(self.names, self.reduced) if not keep],
            "absorbed": self.absorbed,
        }


def convention_order(names) -> np.ndarray:
    """Indices of ``names`` in the convention's priority.

    Base errors, tool (or marker) errors, then on a placement chain
    (:mod:`invcal.model.chain`) the joint offsets, then every other error in
    layout order (the D-H errors of a D-H robot, link by link).
    """
    names = list(names)
    frames = [k for k, n in enumerate(names) if n.startswith("dbase_")] + \
             [k for k, n in enumerate(names) if n.startswith(("dtool_", "dmarker_"))]
    offsets = [k for k, n in enumerate(names) if n.endswith((".dtheta_rad", ".doffset_mm"))]
    first = set(frames) | set(offsets)
    # placement errors, from the tool end back to the base: a shift along a joint's axis commutes with its
    # motion and duplicates the next placement's shift; with the next placement first, the duplicate held is
    # the shift along the axis itself, exactly one column (a well-conditioned choice, unlike a combination)
    groups = {}
    for k, n in enumerate(names):
        if k not in first and "." in n:
            groups.setdefault(n.rsplit(".", 1)[0], []).append(k)
    placement = [k for group in reversed(list(groups.values())) for k in group]
    rest = [k for k in range(len(names)) if k not in first and k not in set(placement)]
    return np.array(frames + offsets + placement + rest, dtype=int)


def keep_in_order(A, order, tol=RANK_TOL):
    """Greedy selection: each column of ``A``, in ``order``, is kept unless it depends on those kept before it.

    Parameters
    ----------
    A : ndarray, shape (rows, L)
        Columns of nonzero length (their scale does not matter: each is
        judged by the part of its unit column orthogonal to the kept ones).
    order : array_like of int
        The priority.
    tol : float
        Relative: a unit column with an orthogonal part shorter than ``tol`` is dropped.

    Returns
    -------
    keep : ndarray of bool, shape (L,)
    ratio : ndarray, shape (L,)
        Length of each unit column's part orthogonal to the columns kept before it.
    """
    A = np.asarray(A, dtype=float)
    U = A / np.linalg.norm(A, axis=0)
    basis = np.zeros((A.shape[0], 0))
    keep = np.zeros(A.shape[1], dtype=bool)
    ratio = np.zeros(A.shape[1])
    for j in order:
        v = U[:, j].copy()
        for _ in range(2):  # Gram-Schmidt, twice: orthogonal to rounding
            v -= basis @ (basis.T @ v)
        r = float(np.linalg.norm(v))
        ratio[j] = r
        if r > tol:
            keep[j] = True
            basis = np.column_stack([basis, v / r])
    return keep, ratio


def analyse(A, names, configurations: int, keep=None) -> Identifiability:
    """Identifiability of the columns of ``A`` (already weighted), named ``names``.

    ``keep`` (bool over ``names``) is the identifiable subset to report what
    absorbs what against; default the convention's (:func:`convention_order`,
    :func:`keep_in_order`) on ``A`` itself.
    """
    norms = np.linalg.norm(A, axis=0)
    if np.any(norms == 0):
        zero = [n for n, v in zip(names, norms) if v == 0]
        raise ValueError(f"parameters with no effect on any measured pose: {', '.join(zero)}")
    As = A / norms
    _, s, Vt = np.linalg.svd(As, full_matrices=False)
    rank = int(np.sum(s > RANK_TOL * s[0]))
    L = norms.size
    cond = s[0] / s[-1] if s.size == L and s[-1] > RANK_TOL * s[0] else np.inf
    with np.errstate(divide="ignore"):
        O1 = float(np.exp(np.mean(np.log(s)))) / np.sqrt(configurations)
    null = []
    for v in Vt[rank:]:  # unit vectors; sign fixed so the largest coefficient is positive
        v = v if v[np.argmax(np.abs(v))] > 0 else -v
        terms = [(c, n) for c, n in zip(v, names) if abs(c) >= 0.05]
        null.append(" ".join(f"{'-' if c < 0 else '+'} {abs(c):.3f} {n}" for c, n in terms).lstrip("+ "))
    if keep is None:
        reduced, _ = keep_in_order(A, convention_order(names))
    else:
        reduced = np.asarray(keep, dtype=bool).copy()
    kept = np.flatnonzero(reduced)
    absorbed = []
    for j in np.flatnonzero(~reduced):
        c = np.linalg.lstsq(A[:, kept], A[:, j], rcond=None)[0]
        share = np.abs(c) * norms[kept] / norms[j]  # each term's part of the column, scale-free
        terms = [f"{c[k]:+.4g} {names[kept[k]]}" for k in np.argsort(-share) if share[k] >= 0.05]
        absorbed.append(f"{names[j]} = {' '.join(terms) or '0'}")
    sL = float(s[-1]) if s.size == L else 0.0
    return Identifiability(list(names), s, rank, float(cond), float(O1), sL / float(s[0]), sL,
                           sL ** 2 / float(s[0]), null, reduced, absorbed)


def identifiability(robot, q, weights_diag, free=None, frames=False, marker=None) -> Identifiability:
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
    marker : array_like of int, shape (M,), optional
        The marker each row measures (a chain with markers).
    """
    names = robot.error_names(frames)
    if free is not None:
        free = np.asarray(free, dtype=bool)
        names = [n for n, f in zip(names, free) if f]
    # the factor has the stack's Aᵀ A (the unmeasured rows are zero in the stack), so the same analysis
    return analyse(measured_factor(robot, q, weights_diag, frames, marker, free), names, np.asarray(q).shape[0])


@dataclass(frozen=True)
class UnexcitedJoint:
    """A joint that does not move in the measurements.

    Attributes
    ----------
    joint : int
        1-based.
    spread_rad : float
        ``max - min`` of its commanded values.
    tolerance_rad : float
        The spread below which it counts as not moving (:data:`UNEXCITED_FRACTION`).
    value_rad : float
        The mean of its commanded values, where the identified model holds.
    """

    joint: int
    spread_rad: float
    tolerance_rad: float
    value_rad: float

    def __str__(self):
        return (f"joint {self.joint} (q{self.joint} spread {self.spread_rad:.3g} rad, below "
                f"{self.tolerance_rad:.3g} rad = {UNEXCITED_FRACTION:g} of its range)")


def unexcited_joints(robot, q) -> list:
    """The joints whose commanded values in ``q`` ``(M, n)`` (rad) hardly move (:data:`UNEXCITED_FRACTION`)."""
    q = np.asarray(q, dtype=float)
    full = np.where(robot.prismatic, PRISMATIC_SPAN_MM, 2 * np.pi)  # a turn, or a metre of travel
    span = np.minimum(np.asarray(robot.upper) - np.asarray(robot.lower), full)
    tol = np.maximum(UNEXCITED_FRACTION * span, UNEXCITED_FLOOR_RAD)
    spread = np.ptp(q, axis=0) if q.shape[0] else np.zeros(robot.n)
    return [UnexcitedJoint(j + 1, float(spread[j]), float(tol[j]), float(q[:, j].mean()) if q.shape[0] else 0.0)
            for j in range(robot.n) if spread[j] < tol[j]]


def generic_configurations(robot, count=None, hold=None) -> np.ndarray:
    """``(count, n)`` configurations drawn uniformly within the joint limits (one turn where unlimited), seed 0.

    They decide the redundancy *structure* (what duplicates what for any
    data), independently of a measurement file's rows. ``hold`` ``{joint
    index (0-based): value (rad)}`` fixes joints, as measurements in which
    they do not move. Default ``count``: ``max(100, 3 L)`` for the ``L =
    4 n + 12`` parameters.
    """
    count = count or max(100, 3 * len(robot.error_names(True)))
    half = np.where(robot.prismatic, PRISMATIC_SPAN_MM / 2, np.pi)
    lower = np.where(np.isfinite(robot.lower), robot.lower, -half)
    upper = np.where(np.isfinite(robot.upper), robot.upper, half)
    upper = np.minimum(upper, lower + 2 * half)
    q = np.random.default_rng(0).uniform(lower, upper, (count, robot.n))
    for j, value in (hold or {}).items():
        q[:, j] = value
    return q


@dataclass(frozen=True)
class Selection:
    """What :func:`select_free` chose, and why.

    Attributes
    ----------
    free : ndarray of bool, shape (4 n [+ 12],)
        The parameters to identify (the convention's, module docstring).
    info : Identifiability
        The analysis, on the measurements, of the allowed parameters that
        have an effect (null space, what absorbs what against ``free``).
    no_effect : list of str
        Allowed parameters that move no measured quantity at all.
    dropped : list of str
        Allowed parameters left out (held at nominal): ``no_effect``,
        ``redundant`` and ``unexcited_held``.
    redundant : list of str
        Held at nominal by the convention: a parameter earlier in the
        priority does what they do.
    unexcited : list of UnexcitedJoint
        Joints that do not move in the measurements.
    unexcited_held : list of str
        Parameters held at nominal because only an unexcited joint's motion
        would tell them from the others (the identified model then holds at
        that joint's value only).
    free_info : Identifiability or None
        The measurements' analysis of ``free`` (its condition number is the
        identification's); ``None`` when a free parameter moves nothing in
        the measurements (named in ``undetermined``).
    undetermined : list of str
        What the measurements cannot determine among ``free``: combinations
        (null space), or parameters with no effect on these measurements;
        empty when they determine all of them.
    """

    free: np.ndarray
    info: Identifiability
    no_effect: list
    dropped: list
    redundant: list = field(default_factory=list)
    unexcited: list = field(default_factory=list)
    unexcited_held: list = field(default_factory=list)
    free_info: Identifiability = None
    undetermined: list = field(default_factory=list)


def structural_free(robot, weights_diag, frames=False, allowed=None, hold=None):
    """The convention's choice on the redundancy structure alone, whatever the measurements.

    Returns ``(effect, free)``, bool over ``robot.error_names(frames)``:
    which parameters move anything measured (:data:`EFFECT_TOL`), and the
    convention's free set among ``allowed`` (module docstring), both judged
    on :func:`generic_configurations` (``hold``: joints fixed there).
    """
    allowed = np.ones(len(robot.error_names(frames)), dtype=bool) if allowed is None else np.asarray(allowed, bool)
    q = generic_configurations(robot, hold=hold)
    marker = None
    if frames and robot.marker_names:  # every marker at every configuration
        K = len(robot.marker_names)
        marker = np.repeat(np.arange(K), q.shape[0])
        q = np.tile(q, (K, 1))
    A = weighted_stack(robot, q, weights_diag, frames, marker)
    scaled = np.linalg.norm(A, axis=0) * parameter_scales(robot, frames)
    effect = scaled > EFFECT_TOL * (scaled.max() if scaled.size else 0.0)
    use = allowed & effect
    free = np.zeros(A.shape[1], dtype=bool)
    if use.any():
        keep, _ = keep_in_order(A[:, use], convention_order([n for n, u in zip(robot.error_names(frames), use) if u]))
        free[np.flatnonzero(use)[keep]] = True
    return effect, free


def select_free(robot, q, weights_diag, frames=False, allowed=None, marker=None) -> Selection:
    """The parameters to identify by the convention (module docstring), and whether the measurements determine them.

    Parameters with no effect on the weighted measurements (a tool's rotation
    when only a point is measured, say) are left out first; of the rest, the
    convention keeps, in its priority order, each parameter that is not a
    combination of those kept before it, judged on configurations spread
    over the joint limits with the joints that do not move in ``q`` held at
    their value. ``q`` then decides whether the measurements determine the
    chosen set (``undetermined``), and the null space of all the allowed
    parameters names the combinations the data cannot separate (e.g.
    ``0.707 dd1_mm - 0.707 dbase_z_mm``: the base's height and the first
    link's offset).

    Parameters
    ----------
    robot : DHRobot
        The start model (its base and tool frames are used).
    q : array_like, shape (M, n)
        The measured configurations (rad).
    weights_diag : array_like, shape (6,)
    frames : bool
    allowed : array_like of bool, shape (4 n [+ 12],), optional
    marker : array_like of int, shape (M,), optional
        The marker each row measures (a chain with markers).
    """
    q = np.asarray(q, dtype=float)
    names = robot.error_names(frames)
    L = len(names)
    allowed = np.ones(L, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool).copy()
    unexcited = unexcited_joints(robot, q)
    effect, free_all = structural_free(robot, weights_diag, frames, allowed)
    if unexcited:
        _, free = structural_free(robot, weights_diag, frames, allowed, {u.joint - 1: u.value_rad for u in unexcited})
        free &= free_all
    else:
        free = free_all
    no_effect = [n for n, a, e in zip(names, allowed, effect) if a and not e]
    redundant = [n for n, a, e, f in zip(names, allowed, effect, free_all) if a and e and not f]
    unexcited_held = [n for n, f0, f in zip(names, free_all, free) if f0 and not f]
    dropped = [n for n, a, f in zip(names, allowed, free) if a and not f]

    A = measured_factor(robot, q, weights_diag, frames, marker)  # the same Aᵀ A as the stack, p rows
    norms = np.linalg.norm(A, axis=0)
    scaled = norms * parameter_scales(robot, frames)
    moves = scaled > EFFECT_TOL * (scaled.max() if scaled.size else 0.0)
    use = allowed & effect & moves
    info = analyse(A[:, use], [n for n, u in zip(names, use) if u], q.shape[0], keep=free[use])
    silent = [n for n, f, m in zip(names, free, moves) if f and not m]
    free_info = None
    if silent:
        undetermined = [f"{n} (no effect on these measurements)" for n in silent]
    else:
        free_info = analyse(A[:, free], [n for n, f in zip(names, free) if f], q.shape[0], keep=np.ones(free.sum(), bool))
        undetermined = list(free_info.null_space)
    return Selection(free, info, no_effect, dropped, redundant, unexcited, unexcited_held, free_info, undetermined)
