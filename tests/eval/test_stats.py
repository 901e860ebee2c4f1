"""Paired comparison and sign test against scipy's exact binomial test and hand-computed values."""

import math

import numpy as np
import pytest

from torchrl_hdp.eval.stats import paired_comparison, sign_test


@pytest.mark.parametrize("wins, losses", [(0, 0), (1, 0), (9, 1), (3, 7), (20, 20), (31, 12)])
def test_sign_test_equals_scipy_binomtest(wins, losses):
    stats = pytest.importorskip("scipy.stats")
    n = wins + losses
    expected = 1.0 if n == 0 else stats.binomtest(wins, n, 0.5).pvalue
    assert sign_test(wins, losses) == pytest.approx(expected, rel=1e-12)


def test_sign_test_by_hand():
    # 5 wins, 0 losses: 2 * (1 / 32)
    assert sign_test(5, 0) == pytest.approx(2 / 32)
    with pytest.raises(ValueError, match=">= 0"):
        sign_test(-1, 3)


def test_paired_comparison_by_hand():
    a = [[1.0, 0.0, 0.5], [0.2, 0.2, 0.9]]
    b = [[0.0, 0.0, 0.7], [0.1, 0.4, 0.9]]
    r = paired_comparison(a, b)
    d = np.array([1.0, 0.0, -0.2, 0.1, -0.2, 0.0])
    assert r["n"] == 6 and r["wins"] == 2 and r["losses"] == 2 and r["ties"] == 2
    assert r["mean_diff"] == pytest.approx(d.mean())
    assert r["se"] == pytest.approx(math.sqrt(((d - d.mean()) ** 2).sum() / 5) / math.sqrt(6))
    assert r["per_run_diff"] == pytest.approx([0.8 / 3, -0.1 / 3])
    assert r["sign_p"] == pytest.approx(1.0)
    assert r["mean_a"] == pytest.approx((0.5 + 1.3 / 3) / 2)


def test_paired_comparison_refuses_unpaired_runs():
    with pytest.raises(ValueError, match="same test seeds"):
        paired_comparison([[1.0, 0.0]], [[1.0]])
    with pytest.raises(ValueError, match="same number"):
        paired_comparison([[1.0]], [[1.0], [0.0]])
    with pytest.raises(ValueError, match="non-finite"):
        paired_comparison([[float("nan")]], [[1.0]])
