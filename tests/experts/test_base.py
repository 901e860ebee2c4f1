"""The one interface of the demonstrators (torchrl_hdp.experts.base.ScriptedExpert)."""

from __future__ import annotations

import importlib

import pytest

from torchrl_hdp.experts import ScriptedExpert


def test_an_expert_must_implement_reset_act_and_done():
    class Half(ScriptedExpert):
        phase_names = {0: "only"}

        def reset(self, env, episode_seed=None):
            self.phase = []

    with pytest.raises(TypeError, match="abstract"):
        Half()


@pytest.mark.parametrize("module, name, needs", [
    ("torchrl_hdp.experts.pusht", "PushTExpert", "pymunk"),
    ("torchrl_hdp.experts.robosuite", "RobosuiteExpert", "robosuite"),
    ("torchrl_hdp.experts.tilt", "TiltExpert", "robosuite"),
    ("torchrl_hdp.experts.movet", "MoveTExpert", "robosuite"),
])
def test_every_demonstrator_is_a_scripted_expert(module, name, needs):
    pytest.importorskip(needs)
    cls = getattr(importlib.import_module(module), name)
    assert issubclass(cls, ScriptedExpert)
    # the phase names the datasets' expert_phase codes refer to
    assert cls.phase_names is importlib.import_module(module).PHASE_NAMES


def test_pusht_phase_name_follows_the_phase_codes():
    pytest.importorskip("pymunk")
    from torchrl_hdp.envs.pusht import PushTEnv
    from torchrl_hdp.experts.pusht import PHASE_NAMES, PushTExpert

    env = PushTEnv(max_steps=50)
    env.set_seed(1)
    env.reset()
    expert = PushTExpert(seed=0, imperfect=True)
    expert.reset(env, 1)
    assert expert.phase_name is None
    for _ in range(30):
        action = expert.act(env)
        assert expert.phase_name == PHASE_NAMES[expert.phase[-1]]
        assert action.shape == (2,)
        env.sim.step(tuple(action))
    assert len(expert.phase) == 30
