"""The one parameter-vector layout of invcal.

Every D-H error vector, identification Jacobian column and parameter table in
invcal uses this layout, written down here once:

* per link ``i`` (1-based in reports, 0-based in arrays) four errors, in the
  column order ``(Δa_i [mm], Δd_i [mm], Δα_i [rad], Δθ_i [rad])``;
* link-major: the vector of a robot with ``n`` joints has length ``4 n`` and
  reshapes to ``(n, 4)`` with ``delta.reshape(n, 4)``; entry ``4 i + c`` is
  column ``c`` of link ``i``.

The link transform these parameters enter is (standard Denavit-Hartenberg,
base to flange)::

    A_i = Rz(q_i + θoffset_i) Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]

The factor ``Ry(β_i)`` exists only on a *Hayati link* (Hayati & Mirmirani
1985), used where joint axes ``i`` and ``i + 1`` are (nearly) parallel: there
``d_i`` is ill-conditioned (a tiny tilt of the next axis moves the common
normal far away) and redundant with ``d_{i+1}``, so a Hayati link keeps
``d_i`` fixed and its column 1 holds ``Δβ_i [rad]`` instead of ``Δd_i``. The
vector keeps its length ``4 n`` and its order.

**Base and tool frames.** A robot may carry a base frame ``B`` (its base
in the instrument's coordinates) and a tool frame ``X`` (the measured point
or frame in flange coordinates); the end frame is ``B A_1 ... A_n X``. When
they are identified too, 12 entries follow the ``4 n`` D-H errors, in the
order of :data:`FRAME_NAMES`: the base error ``(dx, dy, dz [mm], rx, ry, rz
[rad])`` applied on the right in the base's own coordinates, ``B' = B P(δ)``
(so ``dbase_z`` is a shift along the robot's ``z0`` and ``dbase_rz`` a turn
about it: exactly what ``Δd1`` and ``Δθ1`` do), then the tool error, same
order, applied on the right in tool coordinates, ``X' = X P(δ)``, where
``P(δ)`` is the rigid transform with translation ``(dx, dy, dz)`` and
rotation vector ``(rx, ry, rz)``.
"""

from __future__ import annotations

import numpy as np

#: Column names of the ``(n, 4)`` error matrix, each with its unit.
ERROR_COLUMNS: tuple[str, ...] = ("a_mm", "d_mm", "alpha_rad", "theta_rad")
#: Column 1 of a Hayati link.
HAYATI_COLUMN = "beta_rad"

N_COLUMNS = len(ERROR_COLUMNS)

#: Names of the 12 base and tool errors that follow the D-H errors.
FRAME_NAMES: tuple[str, ...] = tuple(
    f"d{frame}_{axis}_{unit}"
    for frame in ("base", "tool")
    for axis, unit in (("x", "mm"), ("y", "mm"), ("z", "mm"), ("rx", "rad"), ("ry", "rad"), ("rz", "rad"))
)
N_FRAME = len(FRAME_NAMES)


def link_columns(hayati: bool) -> tuple[str, ...]:
    """Column names of one link's four errors."""
    if hayati:
        return (ERROR_COLUMNS[0], HAYATI_COLUMN) + ERROR_COLUMNS[2:]
    return ERROR_COLUMNS


def parameter_names(n: int, hayati=None) -> list[str]:
    """Names of the ``4 n`` entries of an error vector, in layout order.

    Parameters
    ----------
    n : int
        Number of joints.
    hayati : array_like of bool, shape (n,), optional
        Which links are Hayati links (column 1 is ``Δβ``).

    Returns
    -------
    list of str
        ``["da1_mm", "dd1_mm", "dalpha1_rad", "dtheta1_rad", "da2_mm", ...]``.
    """
    hayati = np.zeros(n, dtype=bool) if hayati is None else np.asarray(hayati, dtype=bool)
    names = []
    for i in range(n):
        for col in link_columns(bool(hayati[i])):
            quantity, unit = col.split("_")
            names.append(f"d{quantity}{i + 1}_{unit}")
    return names


def is_length(n: int, hayati=None, frames=False) -> np.ndarray:
    """``(4 n,)`` (``(4 n + 12,)`` with frames) bool: which entries are lengths (mm), not angles (rad)."""
    hayati = np.zeros(n, dtype=bool) if hayati is None else np.asarray(hayati, dtype=bool)
    mask = np.zeros((n, N_COLUMNS), dtype=bool)
    mask[:, 0] = True
    mask[:, 1] = ~hayati
    mask = mask.ravel()
    if frames:
        mask = np.concatenate([mask, [name.endswith("_mm") for name in FRAME_NAMES]])
    return mask


def split_errors(delta, n: int):
    """Split an error vector into D-H errors ``(n, 4)`` and frame errors ``(12,)`` (zeros if absent).

    Accepts ``(n, 4)``, ``(4 n,)`` or ``(4 n + 12,)``.
    """
    arr = np.asarray(delta, dtype=float)
    if arr.shape == (N_COLUMNS * n + N_FRAME,):
        frame = arr[N_COLUMNS * n:].copy()
        if not np.all(np.isfinite(frame)):
            raise ValueError("frame errors must be finite")
        return as_error_matrix(arr[: N_COLUMNS * n], n), frame
    return as_error_matrix(arr, n), np.zeros(N_FRAME)


def as_error_matrix(delta, n: int) -> np.ndarray:
    """Return D-H errors as a float ``(n, 4)`` matrix.

    Parameters
    ----------
    delta : array_like, shape (n, 4) or (4 n,)
        Errors in the layout of this module (mm and rad).
    n : int
        Number of joints.

    Raises
    ------
    ValueError
        If the shape is neither ``(n, 4)`` nor ``(4 n,)`` or a value is not
        finite.
    """
    arr = np.asarray(delta, dtype=float)
    if arr.shape == (N_COLUMNS * n,):
        arr = arr.reshape(n, N_COLUMNS)
    if arr.shape != (n, N_COLUMNS):
        raise ValueError(
            f"D-H errors must have shape ({n}, {N_COLUMNS}), ({N_COLUMNS * n},) or, with base and tool "
            f"errors, ({N_COLUMNS * n + N_FRAME},); got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("D-H errors must be finite")
    return arr.copy()
