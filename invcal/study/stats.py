"""Intervals and paired comparisons over seeds, and the sentences that state them.

Every comparative sentence of ``REPORT.md`` ("A beats B", "x times better")
comes from :func:`paired` and :func:`comparison_sentence`: the paired
differences ``A - B`` over the seeds with their 95 % t-interval, and the
ratio ``A / B`` as the geometric mean of the per-seed ratios with the
t-interval of their logarithm. A verdict is only stated when its interval
excludes zero (difference) and one (ratio); otherwise the sentence says
that the interval includes zero.
"""

from __future__ import annotations

import numpy as np
import scipy.stats


def t_interval(values, level=0.95):
    """``(mean, low, high)`` of the t-interval of the mean (NaN bounds for fewer than 2 values)."""
    v = np.asarray(values, dtype=float)
    m = float(v.mean())
    if v.size < 2:
        return m, float("nan"), float("nan")
    h = float(scipy.stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return m, m - h, m + h


def paired(a, b, level=0.95) -> dict:
    """Paired comparison of ``a`` and ``b`` (one value per seed, same order, smaller is better).

    Returns
    -------
    dict
        ``n``, ``difference`` / ``difference_low`` / ``difference_high`` (mean of ``a - b`` and its
        t-interval), ``ratio`` / ``ratio_low`` / ``ratio_high`` (geometric mean of ``a / b`` and the
        back-transformed t-interval of the mean log-ratio; NaN when a value is not positive),
        ``wins`` (seeds where ``a < b``) and ``p_value`` (two-sided paired t-test of ``a - b``).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"need two equal 1-D arrays, got {a.shape} and {b.shape}")
    d, lo, hi = t_interval(a - b, level)
    if np.all(a > 0) and np.all(b > 0):
        r, rlo, rhi = (float(np.exp(v)) for v in t_interval(np.log(a / b), level))
    else:
        r = rlo = rhi = float("nan")
    diff = a - b
    if a.size < 2:
        p = float("nan")
    elif np.all(diff == diff[0]):
        p = 1.0 if diff[0] == 0 else 0.0
    else:
        p = float(scipy.stats.ttest_1samp(diff, 0.0).pvalue)
    return {"n": int(a.size), "difference": d, "difference_low": lo, "difference_high": hi,
            "ratio": r, "ratio_low": rlo, "ratio_high": rhi, "wins": int(np.sum(a < b)), "p_value": p}


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjustment of ``p_values`` (family-wise error over all of them), same order.

    NaN stays NaN and does not count in the family.
    """
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    order = ok[np.argsort(p[ok], kind="stable")]
    m = order.size
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        out[i] = running
    return out


def _num(x, unit):
    digits = 3 if abs(x) >= 0.01 else 4
    return f"{x:.{digits}f} {unit}" if abs(x) >= 1e-4 or x == 0 else f"{x:.2g} {unit}"


def _ratio_bound(x) -> str:
    """A ratio bound with enough digits to show on which side of 1 it lies."""
    return f"{x:.3g}" if abs(x - 1.0) >= 0.01 else f"{x:.4f}"


def comparison_sentence(a: str, b: str, c: dict, unit="mm", what="mean position error") -> str:
    """One sentence comparing ``a`` with ``b`` from :func:`paired`'s ``c``.

    A verdict ("lower", "higher") is stated only when the 95 % interval of ``a - b`` excludes zero and,
    when ``c`` has ``p_holm`` (Holm's adjustment over every comparison of the study), that p is at most
    0.05; otherwise the sentence says the difference is not detectable, and why.
    """
    d, lo, hi = c["difference"], c["difference_low"], c["difference_high"]
    interval = f"95 % interval {_num(lo, unit)} to {_num(hi, unit)}"
    n = c["n"]
    p_holm = c.get("p_holm", float("nan"))
    holm = f"; Holm-adjusted p = {p_holm:.2g}" if np.isfinite(p_holm) else ""
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0.0 <= hi:
        return (f"`{a}` and `{b}` do not differ detectably in {what} over the {n} seeds: `{a}` − `{b}` ="
                f" {_num(d, unit)} ({interval}, which includes zero; `{a}` lower in {c['wins']} of {n}{holm}).")
    if np.isfinite(p_holm) and p_holm > 0.05:
        return (f"`{a}` and `{b}` do not differ detectably in {what} over the {n} seeds once every comparison of"
                f" the study is accounted for: `{a}` − `{b}` = {_num(d, unit)} ({interval}, which excludes zero,"
                f" but Holm-adjusted p = {p_holm:.2g}; `{a}` lower in {c['wins']} of {n}).")
    better = d < 0
    ratio = ""
    if np.isfinite(c["ratio"]):
        if better:
            ratio = (f", {1 / c['ratio']:.2g} times lower (interval {_ratio_bound(1 / c['ratio_high'])} to"
                     f" {_ratio_bound(1 / c['ratio_low'])})")
        else:
            ratio = (f", {c['ratio']:.2g} times higher (interval {_ratio_bound(c['ratio_low'])} to"
                     f" {_ratio_bound(c['ratio_high'])})")
    verdict = "lower" if better else "higher"
    return (f"`{a}` has a {verdict} {what} than `{b}` over the {n} seeds: by {_num(abs(d), unit)}{ratio};"
            f" `{a}` − `{b}` = {_num(d, unit)} ({interval}; `{a}` lower in {c['wins']} of {n}{holm}).")
