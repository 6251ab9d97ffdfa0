"""Intervals, paired comparisons and Holm's adjustment against scipy and hand-worked values."""

import numpy as np
import pytest
import scipy.stats

from invcal.study.stats import comparison_sentence, holm, paired, t_interval


def test_t_interval_is_scipys():
    v = np.array([0.3, 0.1, 0.25, 0.4, 0.2])
    m, lo, hi = t_interval(v)
    ref = scipy.stats.t.interval(0.95, v.size - 1, loc=v.mean(), scale=scipy.stats.sem(v))
    np.testing.assert_allclose([lo, hi], ref, rtol=1e-12)
    assert m == pytest.approx(v.mean())


def test_paired_is_scipys_paired_t_test_and_the_log_ratio_interval():
    rng = np.random.default_rng(3)
    b = rng.uniform(1, 2, 10)
    a = b * np.exp(rng.normal(-0.3, 0.1, 10))
    c = paired(a, b)
    assert c["p_value"] == pytest.approx(scipy.stats.ttest_rel(a, b).pvalue, rel=1e-12)
    m, lo, hi = t_interval(np.log(a / b))
    np.testing.assert_allclose([c["ratio"], c["ratio_low"], c["ratio_high"]], np.exp([m, lo, hi]), rtol=1e-12)
    assert c["wins"] == int(np.sum(a < b)) and c["n"] == 10


def test_holm_by_hand():
    # m = 4 finite values: sorted 0.01, 0.03, 0.04, 0.2 -> 0.04, 0.09, max(0.09, 0.08), 0.2
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, np.nan, 0.2]), [0.04, 0.09, 0.09, np.nan, 0.2])


def test_the_sentence_follows_the_interval():
    lower = paired(np.array([1.0, 1.1, 0.9, 1.0]), np.array([2.0, 2.1, 1.9, 2.2]))
    assert "has a lower" in comparison_sentence("x", "y", lower)
    tie = paired(np.array([1.0, 2.0, 1.0, 2.0]), np.array([2.0, 1.0, 2.0, 1.0]))
    assert "do not differ detectably" in comparison_sentence("x", "y", tie) and "includes zero" in \
        comparison_sentence("x", "y", tie)


def test_no_verdict_when_holm_says_no():
    c = paired(np.array([1.0, 1.1, 0.9, 1.0]), np.array([2.0, 2.1, 1.9, 2.2]))
    assert "has a lower" in comparison_sentence("x", "y", {**c, "p_holm": 0.01})
    s = comparison_sentence("x", "y", {**c, "p_holm": 0.3})
    assert "do not differ detectably" in s and "excludes zero" in s and "Holm-adjusted p = 0.3" in s
