"""Contract tests of the TensorDict modules: shapes, keys, exploration modes, errors."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy
from torchrl_hdp.modules import ObservationEncoder
from torchrl_hdp.modules.policy import round_contact

OBS, ACT, CON, T_O, T_P = 6, 2, 3, 2, 8
BATCHES = [(), (1,), (7,), (3, 5)]


def small_guider(**kw):
    return Guider(OBS, CON, T_O, hidden_dims=(32, 32), num_diffusion_steps=5, **kw)


def small_actor(**kw):
    kw.setdefault("down_dims", (16, 32))
    return Actor(OBS, ACT, CON, T_O, T_P, **kw)


def small_critic(**kw):
    return Critic(OBS, ACT, CON, T_O, T_r=4, hidden_dims=(32,), **kw)


def make_td(batch, pc=False, seed=0):
    g = torch.Generator().manual_seed(seed)
    data = {
        "observation": torch.randn(*batch, T_O, OBS, generator=g),
        "objective_contact": torch.randn(*batch, CON, generator=g),
        "action": torch.randn(*batch, T_P, ACT, generator=g),
    }
    if pc:
        data["point_cloud"] = torch.randn(*batch, T_O, 32, 3, generator=g)
    return TensorDict(data, batch)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("pc", [False, True])
def test_output_shapes_and_dtypes(batch, pc):
    torch.manual_seed(0)
    td = make_td(batch, pc)
    out = small_guider(point_cloud=pc)(td.clone())
    assert out["objective_contact"].shape == (*batch, CON)
    assert out["objective_contact"].dtype == torch.float32
    out = small_actor(point_cloud=pc)(td.clone().exclude("action"))
    assert out["action"].shape == (*batch, T_P, ACT)
    assert out["action"].dtype == torch.float32
    out = small_critic(point_cloud=pc)(td.clone())
    assert out["state_action_value"].shape == (*batch, 1)
    policy = HDPPolicy(small_guider(point_cloud=pc), small_actor(point_cloud=pc), T_a=4)
    out = policy(td.clone().exclude("objective_contact", "action"))
    assert out["action_plan"].shape == (*batch, T_P, ACT)
    assert out["action_chunk"].shape == (*batch, 4, ACT)
    assert out["guider_contact"].shape == (*batch, CON)
    # the executed actions are indices T_o-1 … T_o-2+T_a of the plan
    torch.testing.assert_close(out["action_chunk"], out["action_plan"][..., T_O - 1:T_O + 3, :])


def test_configurable_keys():
    td = TensorDict({
        ("obs", "state"): torch.randn(4, T_O, OBS),
        "cloud": torch.randn(4, T_O, 16, 3),
    }, [4])
    guider = small_guider(point_cloud=True, observation_key=("obs", "state"),
                          point_cloud_key="cloud", out_key="c_hat")
    actor = small_actor(point_cloud=True, observation_key=("obs", "state"),
                        point_cloud_key="cloud", contact_key="c_hat", out_key="a_hat")
    critic = small_critic(point_cloud=True, observation_key=("obs", "state"),
                          point_cloud_key="cloud", contact_key="c_hat", action_key="a_hat",
                          out_key="q")
    assert guider.in_keys == [("obs", "state"), "cloud"] and guider.out_keys == ["c_hat"]
    assert actor.in_keys == [("obs", "state"), "cloud", "c_hat"]
    assert critic.in_keys == [("obs", "state"), "cloud", "c_hat", "a_hat"]
    critic(actor(guider(td)))
    assert td["q"].shape == (4, 1) and td["a_hat"].shape == (4, T_P, ACT)
    assert set(td.keys()) == {"obs", "cloud", "c_hat", "a_hat", "q"}


def test_deterministic_is_reproducible_and_random_is_not():
    policy = HDPPolicy(small_guider(), small_actor(), T_a=4)
    td = make_td((3,)).exclude("objective_contact", "action")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = policy(td.clone())["action_plan"]
        b = policy(td.clone())["action_plan"]
    assert torch.equal(a, b)
    torch.manual_seed(1)
    with set_exploration_type(ExplorationType.RANDOM):
        c = policy(td.clone())["action_plan"]
        d = policy(td.clone())["action_plan"]
    assert not torch.allclose(c, d)
    # the module-level generator makes RANDOM reproducible too
    actor = small_actor(generator=torch.Generator().manual_seed(5))
    x = actor(make_td((2,)))["action"]
    actor.generator.manual_seed(5)
    assert torch.equal(actor(make_td((2,)))["action"], x)


def test_observation_encoder_runs_once_per_policy_call():
    guider, actor = small_guider(point_cloud=True), small_actor(point_cloud=True)
    calls = {"guider": 0, "actor": 0, "denoiser": 0}

    def counter(name):
        return lambda *args: calls.__setitem__(name, calls[name] + 1)

    guider.encoder.register_forward_hook(counter("guider"))
    actor.encoder.register_forward_hook(counter("actor"))
    # the policy's Actor samples through its built-once plan: count the steps it runs
    policy = HDPPolicy(guider, actor, T_a=4)
    plan_denoiser = actor.plans.denoiser

    def counted_denoiser(*args):
        fn, tick = plan_denoiser(*args), counter("denoiser")
        return lambda x, k: (tick(), fn(x, k))[1]

    actor.plans.denoiser = counted_denoiser
    policy(make_td((2,), pc=True).exclude("objective_contact"))
    # one encoder call each, K denoiser calls (10 actor steps by default)
    assert calls == {"guider": 1, "actor": 1, "denoiser": 10}


def test_prompt_replaces_the_guider_contact_row_by_row():
    policy = HDPPolicy(small_guider(), small_actor(), T_a=4)
    td = make_td((2,)).exclude("objective_contact", "action")
    prompt = torch.tensor([[0.3, -0.2, 1.0], [float("nan")] * 3])
    td["prompt"] = prompt
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td)
        assert torch.equal(out["objective_contact"][0], prompt[0])
        # no prompt: the Guider's sample, rounded and masked (the authors' hand-off)
        assert torch.equal(out["objective_contact"][1], round_contact(out["guider_contact"][1]))
        # the Actor really was conditioned on the prompt: a direct call agrees
        direct = policy.actor(td.clone().set("objective_contact", out["objective_contact"]))
    torch.testing.assert_close(direct["action"], out["action_plan"])


def test_no_oc_actor_is_diffusion_policy():
    actor = Actor(OBS, ACT, 0, T_O, T_P, down_dims=(16, 32))
    assert actor.in_keys == ["observation"]
    policy = HDPPolicy(None, actor, T_a=4)
    out = policy(make_td((3,)).exclude("objective_contact", "action"))
    assert "objective_contact" not in out.keys() and out["action_chunk"].shape == (3, 4, ACT)
    with pytest.raises(ValueError, match="needs a Guider"):
        HDPPolicy(None, small_actor())


def test_critic_scores_the_executed_slice():
    critic = small_critic()
    td = make_td((5,))
    q_chunk = critic(td.clone())["state_action_value"]
    sliced = td.clone().set("action", td["action"][:, T_O - 1:T_O - 1 + 4])
    torch.testing.assert_close(critic(sliced)["state_action_value"], q_chunk)
    with pytest.raises(ValueError, match="needs exactly T_r=4"):
        critic(td.clone().set("action", td["action"][:, :3]))


def test_bad_inputs_name_the_key_and_shape():
    td = make_td((4,), pc=True)
    with pytest.raises(ValueError, match=r"'observation' must have shape \(\*batch, 2, 6\)"):
        small_guider()(td.clone().set("observation", torch.randn(4, T_O, OBS + 1)))
    with pytest.raises(KeyError, match="Actor needs the key 'objective_contact'"):
        small_actor()(td.clone().exclude("objective_contact"))
    with pytest.raises(KeyError, match="Guider needs the key 'point_cloud'"):
        small_guider(point_cloud=True)(td.clone().exclude("point_cloud"))
    bad = td.clone()
    bad["point_cloud"][1, 0, 3, 2] = float("nan")
    with pytest.raises(ValueError, match="'point_cloud' contains NaN"):
        small_actor(point_cloud=True)(bad)
    with pytest.raises(ValueError, match="horizon T=10 must be divisible by 4"):
        Actor(OBS, ACT, CON, T_O, 10, down_dims=(16, 32, 64))
    with pytest.raises(ValueError, match="'objective_contact' must have shape"):
        small_actor()(td.clone().set("objective_contact", torch.randn(4, CON + 1)))
    with pytest.raises(ValueError, match="Guider predicts contact_dim=3 but the Actor expects"):
        HDPPolicy(small_guider(), Actor(OBS, ACT, 4, T_O, T_P, down_dims=(16, 32)))


def test_encoder_stacks_the_same_point_across_frames():
    enc = ObservationEncoder(OBS, T_O, point_cloud=True)
    seen = {}
    enc.point_net.register_forward_pre_hook(lambda m, args: seen.setdefault("x", args[0]))
    pc = torch.arange(2 * T_O * 5 * 3, dtype=torch.float32).reshape(2, T_O, 5, 3)
    enc(torch.zeros(2, T_O, OBS), pc)
    # row n of sample b is [xyz of point n at frame 0, xyz of point n at frame 1]
    assert torch.equal(seen["x"][1, 4], torch.cat([pc[1, 0, 4], pc[1, 1, 4]]))
