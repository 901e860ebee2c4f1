"""The Tilt stages' speed-limited target (``Stage.toward``), pure numpy: no simulator."""

import numpy as np
import pytest

from torchrl_hdp.experts.tilt.phases import Stage, StageFailed


def _stage(target):
    stage = Stage()
    stage.phase, stage.target = 2, np.asarray(target, dtype=float)  # 'push'
    return stage


def test_the_target_moves_at_most_speed_toward_the_goal():
    stage = _stage([0.0, 0.0, 0.0])
    # by hand: the goal is 5 away along (0.6, 0.8): one step of 0.5 lands on (0.3, 0.4)
    assert stage.toward(np.array([3.0, 4.0, 0.0]), 0.5) == pytest.approx(5.0)
    np.testing.assert_allclose(stage.target, [0.3, 0.4, 0.0])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_goal_fails_the_stage_and_leaves_the_target(bad):
    stage = _stage([0.1, 0.2, 0.9])
    with pytest.raises(StageFailed, match="non-finite goal .* in phase 'push'") as err:
        stage.toward(np.array([0.1, bad, 0.9]), 0.01)
    assert err.value.reason.startswith("non-finite goal")
    np.testing.assert_array_equal(stage.target, [0.1, 0.2, 0.9])  # never a NaN command
