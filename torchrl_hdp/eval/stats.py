"""Comparing two methods the way the study does: paired per test seed, pooled over training seeds.

Run ``k`` of method A and run ``k`` of method B (the same training seed) are both scored on the same
test seeds; each (training seed, test seed) pair gives one difference ``a - b``. The report is the
mean difference with its standard error, the per-training-seed means (the spread a single run
hides), and a two-sided exact sign test over the non-zero differences.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["paired_comparison", "sign_test"]


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact sign test: ``P(|W - n/2| >= |wins - n/2|)`` for ``W ~ Binomial(n, 1/2)``.

    ``n = wins + losses`` (ties are dropped before). Written out (three lines of ``math.comb``)
    rather than taken from scipy, which the base install does not need otherwise.

    Example:
        >>> round(sign_test(9, 1), 4)   # 2 * (1 + 10) / 1024
        0.0215
        >>> sign_test(0, 0)
        1.0
    """
    wins, losses = int(wins), int(losses)
    if wins < 0 or losses < 0:
        raise ValueError(f"wins and losses must be >= 0, got {wins}, {losses}")
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired_comparison(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> dict:
    """A vs B from per-test-seed scores: ``a[k][j]`` is run ``k`` of A on test seed ``j``.

    Returns ``n`` (pairs), ``mean_a``, ``mean_b``, ``mean_diff`` (A − B), ``se`` (its standard
    error over the pooled pairs), ``per_run_diff`` (one mean per training seed), ``wins`` /
    ``losses`` / ``ties`` (pairs where A scored more / less / the same) and ``sign_p``.

    Example:
        >>> r = paired_comparison([[1.0, 0.5, 0.2]], [[0.5, 0.5, 0.1]])
        >>> round(r["mean_diff"], 4), r["wins"], r["ties"], r["losses"]
        (0.2, 2, 1, 0)
    """
    if len(a) != len(b) or not a:
        raise ValueError(f"need the same number (> 0) of runs for A and B, got {len(a)} and "
                         f"{len(b)}")
    diffs, per_run = [], []
    for k, (ra, rb) in enumerate(zip(a, b)):
        ra, rb = np.asarray(ra, dtype=float), np.asarray(rb, dtype=float)
        if ra.shape != rb.shape or ra.ndim != 1 or ra.size == 0:
            raise ValueError(f"run {k}: A has {ra.shape} test-seed scores, B {rb.shape}; they "
                             "must be the same test seeds, in the same order")
        if not (np.isfinite(ra).all() and np.isfinite(rb).all()):
            raise ValueError(f"run {k}: non-finite scores")
        d = ra - rb
        diffs.append(d)
        per_run.append(float(d.mean()))
    d = np.concatenate(diffs)
    n = int(d.size)
    wins, losses = int((d > 0).sum()), int((d < 0).sum())
    return {
        "n": n,
        "mean_a": float(np.mean([np.mean(r) for r in a])),
        "mean_b": float(np.mean([np.mean(r) for r in b])),
        "mean_diff": float(d.mean()),
        "se": float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
        "per_run_diff": per_run,
        "wins": wins,
        "losses": losses,
        "ties": n - wins - losses,
        "sign_p": sign_test(wins, losses),
    }
