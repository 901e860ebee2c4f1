"""What the physics tests share: the k-of-n form of a test over several seeds or cases.

MuJoCo and pymunk round differently on other CPUs and the demonstrators' episodes are chaotic,
so a test never pins one seed's outcome; :func:`at_least` requires k of n cases (each measured to
pass here, n > k for spares) to pass all of a scenario's checks.
"""

from __future__ import annotations

import pytest


def at_least(k: int, cases, check) -> None:
    """Run ``check(case)`` (one scenario's assertions) over ``cases`` until ``k`` have passed;
    fail, listing every failure, if fewer do. It stops at the ``k``-th pass, so it costs no more
    than ``k`` cases where all pass, and a broken behaviour fails them all."""
    passed, failed = 0, []
    for case in cases:
        try:
            check(case)
        except AssertionError as e:
            failed.append(f"case {case!r}: {e}")
            continue
        passed += 1
        if passed >= k:
            return
    pytest.fail(f"{passed} of {len(cases)} cases passed, {k} needed:\n" + "\n".join(failed))
