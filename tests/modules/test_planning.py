"""The built-once planning path (HDPPolicy's plan_weights / plan_compile) against the eager
path: the plain ε-networks called at every step by the same sampler with the same noise, and,
for fp16/int8, the plain networks with their weights dequantised by hand."""

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.diffusion import ddpm_sample
from torchrl_hdp.modules.planning import DenoiserPlans
from torchrl_hdp.nets import ConditionalUnet1D, DenoisingMLP
from torchrl_hdp.nets.mlp_inference import MlpPlan
from torchrl_hdp.nets.quant import PackedLinear
from torchrl_hdp.nets.unet1d_inference import UnetPlan


def _modules(seed: int = 0) -> tuple[Guider, Actor]:
    torch.manual_seed(seed)
    guider = Guider(6, 3, hidden_dims=(32, 16), num_diffusion_steps=20).eval()
    actor = Actor(6, 2, 3, down_dims=(8, 16), num_diffusion_steps=10).eval()
    return guider, actor


def _obs(batch: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(observation=torch.randn(batch, 2, 6, generator=g), batch_size=[batch])


def _eager_plan(policy: HDPPolicy, td: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """The plan by hand: each net's plain forward at every DDPM step, the module's seeded noise
    (DETERMINISTIC exploration draws from ``Generator().manual_seed(deterministic_seed)``)."""
    guider, actor = policy.guider, policy.actor
    with torch.no_grad():
        _, gc = guider.condition_from(td)
        raw = ddpm_sample(lambda x, k: guider.denoiser(x, k, gc), (gc.shape[0], 3),
                          guider.schedule, generator=torch.Generator().manual_seed(0))
        on = raw[:, 2:] > 0.5  # the hand-off: flag rounded, position masked
        contact = torch.cat([raw[:, :2] * on, on.float()], -1)
        ac = torch.cat([actor.encoder(td["observation"], None), contact], -1)
        plan = ddpm_sample(lambda x, k: actor.denoiser(x, k, ac), (gc.shape[0], 16, 2),
                           actor.schedule, generator=torch.Generator().manual_seed(0))
    return raw, plan


def test_fp32_plan_equals_the_eager_path_and_is_built_once():
    guider, actor = _modules()
    policy = HDPPolicy(guider, actor, T_a=8)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for batch, seed in ((1, 1), (3, 2), (2, 3)):
            td = _obs(batch, seed)
            out = policy(td.clone())
            raw, plan = _eager_plan(policy, td)
            torch.testing.assert_close(out["guider_contact"], raw, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(out["action_plan"], plan, atol=1e-5, rtol=1e-5)
    assert (guider.plans.builds, actor.plans.builds) == (1, 1)  # not once per call


def test_a_weight_change_rebuilds_the_plan():
    guider, actor = _modules()
    policy = HDPPolicy(guider, actor, T_a=8)
    td = _obs(2, 4)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        policy(td.clone())
        with torch.no_grad():  # an optimiser step: in place, the same storage
            for p in actor.parameters():
                p.mul_(1.1)
        out = policy(td.clone())
        _, plan = _eager_plan(policy, td)
    torch.testing.assert_close(out["action_plan"], plan, atol=1e-5, rtol=1e-5)
    assert actor.plans.builds == 2 and guider.plans.builds == 1


def test_weights_made_under_inference_mode_plan():
    """Inference tensors keep no version counter (bench_modules loads weights that way)."""
    with torch.inference_mode():
        guider, actor = _modules()
        policy = HDPPolicy(guider, actor, T_a=8)
        td = _obs(2, 5)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            out = policy(td.clone())
            raw, plan = _eager_plan(policy, td)
    torch.testing.assert_close(out["action_plan"], plan, atol=1e-5, rtol=1e-5)
    assert actor.plans.builds == 1


def test_a_copied_policy_builds_its_own_plan():
    guider, actor = _modules()
    policy = HDPPolicy(guider, actor, T_a=8, plan_weights="fp16")
    td = _obs(1, 5)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first = policy(td.clone())["action_plan"]
        twin = copy.deepcopy(policy)
        assert twin.actor.plans.builds == 0 and twin.actor.plans.weights == "fp16"
        torch.testing.assert_close(twin(td.clone())["action_plan"], first)


def _dequantised_unet(net: ConditionalUnet1D, fmt: str) -> ConditionalUnet1D:
    """``net`` with every convolution weight replaced by its fp16 / int8 value, by hand.

    int8: one symmetric scale per GEMM output row, max |row| / 127: a Conv1d's rows are its
    output channels; the transposed up-sampling conv's are (output channel, tap) pairs.
    The FiLM heads and the step encoder are not packed (their tables are built in fp32).
    """
    net = copy.deepcopy(net)

    def deq(w: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
        if fmt == "fp16":
            return w.half().float()
        s = w.abs().amax(dim=dims, keepdim=True) / 127
        return torch.round(w / s).clamp(-128, 127) * s

    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.Conv1d):
                m.weight.copy_(deq(m.weight, (1, 2)))  # (C_out, C_in, K): a row per C_out
            elif isinstance(m, torch.nn.ConvTranspose1d):
                m.weight.copy_(deq(m.weight, (0,)))  # (C_in, C_out, 4): per (C_out, tap)
    return net


@pytest.mark.parametrize("fmt, tol", [("fp16", 1e-4), ("int8", 0.1)])
def test_packed_unet_against_hand_dequantised_weights(fmt, tol):
    """fp16 is weight-only: equal to the dequantised net up to fp32 rounding (1e-4 of the
    output's size). int8 also quantises each GEMM's input to 7 bits per call, so it is only
    within 10 % of the output's size (a property of the method, not a bound on the score)."""
    torch.manual_seed(0)
    net = ConditionalUnet1D(2, 9, down_dims=(16, 32, 64)).eval()
    g, x = torch.randn(3, 9), torch.randn(3, 16, 2)
    k = torch.tensor([0, 4, 9])
    with torch.no_grad():
        ref = _dequantised_unet(net, fmt)(x, k, g)
        plan = UnetPlan(net, range(10), 10, fmt)
        out = plan.denoise(x, k, plan.condition(g))
        exact = net(x, k, g)
    err = float((out - ref).abs().max() / ref.abs().max())
    assert err < tol
    if fmt == "fp16":  # the comparison sees the rounding: the dequantised net is the closer
        assert err < float((out - exact).abs().max() / ref.abs().max())


def test_packed_mlp_fp16_against_hand_dequantised_weights():
    torch.manual_seed(0)
    net = DenoisingMLP(3, 7, hidden_dims=(64, 32)).eval()
    c, x, k = torch.randn(4, 7), torch.randn(4, 3), torch.tensor([1, 5, 9, 0])
    ref_net = copy.deepcopy(net)
    with torch.no_grad():
        for lin in list(ref_net.mlp)[1:]:  # the hidden layers are packed, the first is not
            if isinstance(lin, torch.nn.Linear):
                lin.weight.copy_(lin.weight.half().float())
        plan = MlpPlan(net, range(10), 10, "fp16")
        torch.testing.assert_close(plan.denoise(x, k, plan.condition(c)), ref_net(x, k, c),
                                   atol=1e-5, rtol=1e-4)


def test_int8_linear_is_fbgemms_dynamic_quantisation_by_hand():
    """int8 weights (per-row max/127) and the input quantised per call to 7 bits
    (affine over [min(x, 0), max(x, 0)]), int32 sums: reproduced by hand to fp32 rounding."""
    g = torch.Generator().manual_seed(0)
    w, b, x = torch.randn(48, 40, generator=g), torch.randn(48, generator=g), \
        3 * torch.randn(5, 40, generator=g)
    s = w.abs().amax(1, keepdim=True) / 127
    wd = torch.round(w / s).clamp(-128, 127) * s
    lo, hi = min(float(x.min()), 0.0), max(float(x.max()), 0.0)
    sx = (hi - lo) / 127
    zp = min(max(round(-lo / sx), 0), 127)
    xd = (torch.round(x / sx) + zp).clamp(0, 127).sub(zp) * sx
    torch.testing.assert_close(PackedLinear(w, b, "int8")(x), xd @ wd.t() + b,
                               atol=1e-4, rtol=1e-5)


def test_compiled_plan_equals_eager_and_recompiles_boundedly():
    """torch.compile of the whole sampling chain (the eager backend: dynamo's tracing and
    guards are the same as inductor's, without its minutes of codegen here): the eager path's
    numbers (its noise drawn in the same order), and the compiled graphs stay bounded while
    observations and batch sizes change."""
    torch._dynamo.reset()
    guider, actor = _modules()
    policy = HDPPolicy(guider, actor, T_a=8)
    for m in (guider, actor):
        m.set_plan("fp32", True, backend="eager")
    counters = torch._dynamo.utils.counters
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for i, batch in enumerate((1, 3, 2, 5, 1, 4, 3)):
            td = _obs(batch, 10 + i)
            out = policy(td.clone())
            raw, plan = _eager_plan(policy, td)
            torch.testing.assert_close(out["guider_contact"], raw, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(out["action_plan"], plan, atol=1e-5, rtol=1e-5)
            if i == 2:
                graphs = counters["stats"]["unique_graphs"]
    # two frames (the Guider's and the Actor's chain), each static once then dynamic in B
    assert 2 <= counters["stats"]["unique_graphs"] == graphs <= 4
    assert (guider.plans.builds, actor.plans.builds) == (1, 1)


def test_bad_plan_options_name_the_key_and_the_choices():
    guider, actor = _modules()
    with pytest.raises(ValueError, match=r"plan_weights must be one of fp32, fp16, int8; "
                                         r"got 'bf16'"):
        HDPPolicy(guider, actor, plan_weights="bf16")
    with pytest.raises(TypeError, match="plan_compile must be True or False, got 'yes'"):
        HDPPolicy(guider, actor, plan_compile="yes")
    with pytest.raises(ValueError, match="weights='fp16' needs a float32 net on the CPU"):
        UnetPlan(actor.denoiser.double(), range(10), 10, "fp16")
    with pytest.raises(TypeError, match="no sampling plan for a Linear"):
        DenoiserPlans().plan(torch.nn.Linear(2, 2), range(2), 2)


def test_config_keys_are_checked():
    from torchrl_hdp.recipe import compose

    assert compose("pusht", "hdp", "smoke").model.plan_weights == "fp32"
    with pytest.raises(SystemExit, match=r"model.plan_weights='bf16'.*one of \['fp32', "
                                         r"'fp16', 'int8'\]"):
        compose("pusht", "hdp", "smoke", ["model.plan_weights=bf16"])
    with pytest.raises(SystemExit, match=r"model.plan_compile"):
        compose("pusht", "hdp", "smoke", ["model.plan_compile=3"])


def test_config_ddim_keys_pick_the_samplers():
    from torchrl_hdp.diffusion import sample
    from torchrl_hdp.recipe import compose
    from torchrl_hdp.recipe.parts import make_modules

    guider, actor, _ = make_modules(compose("pusht", "hdp", "smoke"), 20)
    assert guider.sampler.kind == actor.sampler.kind == "ddpm"  # null: DDPM over all K
    cfg = compose("pusht", "hdp", "smoke", ["model.actor_ddim=5", "model.guider_ddim=2"])
    guider, actor, _ = make_modules(cfg, 20)
    assert (actor.sampler.kind, actor.sampler.num_inference_steps) == ("ddim", 5)
    assert (guider.sampler.kind, guider.sampler.num_inference_steps) == ("ddim", 2)
    # DDIM 5 of the Actor's K = 10 queries the ε-network at k = 8, 6, 4, 2, 0 (leading spacing)
    seen = []
    denoise = actor.denoiser_for(torch.zeros(1, actor.denoiser.global_cond_dim), grad=False)
    sample(lambda x, k: seen.append(int(k[0])) or denoise(x, k), (1, actor.T_p, 2),
           actor.schedule, actor.sampler)
    assert seen == [8, 6, 4, 2, 0]
    with pytest.raises(ValueError, match=r"model.actor_ddim=11 must be <= model.actor_steps=10"):
        make_modules(compose("pusht", "hdp", "smoke", ["model.actor_ddim=11"]), 20)
    with pytest.raises(SystemExit, match=r"model.guider_ddim"):
        compose("pusht", "hdp", "smoke", ["model.guider_ddim=0"])


def test_compile_applies_to_fp32_plans_only():
    """Packed fp16/int8 GEMMs break a compiled graph (slower than eager): those plans keep the
    eager chain even with compile=True, and sample the same numbers as without it."""
    guider, actor = _modules()
    actor.set_plan("fp16", True, backend="eager")
    assert not actor.plans.compiles and DenoiserPlans("fp32", True).compiles
    td = _obs(2, 3)
    td["objective_contact"] = torch.zeros(2, 3)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = actor.sample_from(td.clone())[1]
        actor.set_plan("fp16", False)
        torch.testing.assert_close(actor.sample_from(td.clone())[1], a, atol=0, rtol=0)
