"""Cosine and sine of many angles at once, faster than ``numpy.cos`` and ``numpy.sin``.

It stays only while it pays end to end: ``python benchmarks/run.py --tasks
fk_jacobian`` times ``DHRobot.fk_jacobian`` with this table and with numpy's
functions in the same run (rows ``invcal_batched`` and ``invcal_numpy_trig``),
and the table is kept while the ratio is at least 1.3.

NumPy evaluates float64 ``cos`` and ``sin`` one element at a time through
the C library (about 12 ns each on this project's machines), while its
multiplications run on whole SIMD registers; in the batched kinematics the
trigonometric calls were a third of the time. :func:`cos_sin` reduces every
angle to a 1024-point table and a short polynomial, all in vectorised
multiplications and additions::

    x = k h + r,   h = 2π / 1024,  |r| <= h / 2 (Cody-Waite: h = h_hi + h_lo)
    cos x = C_k cos r - S_k sin r,   sin x = S_k cos r + C_k sin r
    cos r ≈ 1 - r²/2 + r⁴/24,        sin r ≈ r - r³/6 + r⁵/120

with ``C_k, S_k`` the correctly rounded cosine and sine of ``k h``. The
truncation errors (``r⁶/720 < 1.2e-18``, ``r⁷/5040 < 5e-22``) are far below
the rounding of the table, so the result is within a few units in the last
place of the exact value (the tests check 4 ulp of 1 against long-double
references). Angles beyond ±1e4 rad (where ``k h_hi`` would stop being
exact) and non-finite angles go to ``numpy.cos``/``numpy.sin`` instead.
"""

from __future__ import annotations

import numpy as np

_M = 1024
_H = 2.0 * np.pi / _M
_H_HI = float(np.round(_H * 2.0**30) / 2.0**30)  # 30 bits: k h_hi is exact for |k| < 2^23
_H_LO = float(np.longdouble(2) * np.longdouble("3.14159265358979323846264338327950288") / _M - _H_HI)
_ANGLES = np.arange(_M, dtype=np.longdouble) * (np.longdouble(2) * np.longdouble("3.14159265358979323846264338327950288")
                                               / _M)
_COS = np.cos(_ANGLES).astype(float)
_SIN = np.sin(_ANGLES).astype(float)
#: Largest |angle| (rad) handled by the table; larger or non-finite angles use numpy.
LIMIT = 1e4


def cos_sin(x):
    """``(cos x, sin x)`` for an array of angles (rad), each of the shape of ``x``."""
    x = np.asarray(x, dtype=float)
    if x.size == 0 or not np.max(np.abs(x)) <= LIMIT:  # also catches NaN and inf
        return np.cos(x), np.sin(x)
    k = np.rint(x * (1.0 / _H))
    r = x - k * _H_HI
    r -= k * _H_LO
    index = k.astype(np.int64)
    index &= _M - 1
    c, s = _COS.take(index), _SIN.take(index)
    r2 = r * r
    sin_r = r2 * (1.0 / 120.0)
    sin_r -= 1.0 / 6.0
    sin_r *= r2
    sin_r += 1.0
    sin_r *= r
    cos_r = r2 * (1.0 / 24.0)
    cos_r -= 0.5
    cos_r *= r2
    cos_r += 1.0
    cos_x = c * cos_r
    cos_x -= s * sin_r
    sin_x = s * cos_r
    sin_x += c * sin_r
    return cos_x, sin_x
