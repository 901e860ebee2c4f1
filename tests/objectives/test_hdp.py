"""HDPLoss: composition, one optimiser step, target updates, key forwarding."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import make_actor, make_critic, make_guider

from torchrl_hdp.objectives import HDPLoss


def _with_clouds(batch, point_cloud: bool, seed: int):
    """A copy of ``batch`` with random 16-point clouds (T_o = 2) now and next, if asked."""
    td = batch.clone()
    if point_cloud:
        g = torch.Generator().manual_seed(seed)
        td["point_cloud"] = torch.randn(*td.shape, 2, 16, 3, generator=g)
        td["next", "point_cloud"] = torch.randn(*td.shape, 2, 16, 3, generator=g)
    return td


def test_compose_step_and_update(batch):
    loss = HDPLoss(make_guider(), make_actor(), make_critic(), eta=1e-2)
    assert {"loss_guider", "loss_qvalue", "loss_actor_bc", "loss_actor_q"} <= set(loss.out_keys)
    optim = torch.optim.AdamW(loss.parameters(), lr=1e-3)
    before = batch.clone()
    tgt = loss.critic_loss.target_qvalue_network_params.clone()
    out = loss(batch)
    assert set(out.keys()) == set(loss.out_keys)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    optim.step()
    loss.update_targets()
    assert (batch.exclude("td_error") == before).all()
    src = loss.critic_loss.qvalue_network_params.detach()
    expected = tgt.apply(lambda t, s: t + 0.005 * (s - t), src)
    torch.testing.assert_close(
        loss.critic_loss.target_qvalue_network_params.to_dict(), expected.to_dict()
    )
    # parameters are listed once each (the actor loss does not re-register the critic)
    ids = [id(p) for p in loss.parameters()]
    assert len(ids) == len(set(ids))


def test_set_keys_forwarded(batch):
    loss = HDPLoss(make_guider(), make_actor(), make_critic())
    loss.set_keys(observation="obs")
    assert "obs" in loss.in_keys and "observation" not in loss.in_keys
    td = batch.clone()
    td["obs"] = td.pop("observation")
    td["next", "obs"] = td["next"].pop("observation")
    assert loss(td)["loss_qvalue"].isfinite()
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(bogus="x")


def test_diffusion_policy_is_a_configuration(batch):
    loss = HDPLoss(None, make_actor(contact_dim=0), None, eta=0.0)
    out = loss(batch.exclude("objective_contact"))
    assert set(out.keys()) == {"loss_actor_bc", "loss_actor_q", "q_actor", "eta"}
    assert out["loss_actor_q"] == 0


@pytest.mark.parametrize("point_cloud", [False, True])
def test_actor_q_term_reuses_critic_embeddings_exactly(batch, point_cloud):
    """Inside HDPLoss the critic loss hands its embeddings of O_t to the actor's Q term: the
    critic's encoder runs twice (O_t, O_{t+T_r}) instead of three times, and every loss and
    gradient equals the parts called one by one (which embed O_t again)."""
    td = _with_clouds(batch, point_cloud, seed=5)
    kw = {"point_cloud": point_cloud}
    torch.manual_seed(0)
    loss = HDPLoss(make_guider(**kw), make_actor(**kw), make_critic(**kw), eta=0.5)
    calls = []
    loss.critic_loss.qvalue_network.encoder.register_forward_hook(lambda *a: calls.append(1))

    def run(together: bool):
        loss.zero_grad(set_to_none=True)
        torch.manual_seed(1)
        if together:
            out = loss(td)
        else:
            out = {}
            for part in loss._parts():
                out.update(part(td).to_dict())
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        grads = {n: p.grad.clone() for n, p in loss.named_parameters() if p.grad is not None}
        return {k: v.detach() for k, v in out.items()}, grads

    calls.clear()
    out_a, grads_a = run(True)
    n_together = len(calls)
    calls.clear()
    out_b, grads_b = run(False)
    # vmapped heads call the encoder once per input; point-cloud encoders loop over the 2 heads
    per_input = 2 if point_cloud else 1
    assert (n_together, len(calls)) == (2 * per_input, 3 * per_input)
    for key in out_b:
        torch.testing.assert_close(out_a[key], out_b[key], rtol=1e-6, atol=1e-7)
    assert set(grads_a) == set(grads_b)
    for name in grads_b:
        torch.testing.assert_close(grads_a[name], grads_b[name], rtol=1e-5, atol=1e-7)
    # keys that differ between the parts: no hand-over (the actor embeds its own entry)
    loss.actor_loss.set_keys(observation="obs_actor")
    other = td.clone().set("obs_actor", td["observation"] + 1)
    calls.clear()
    loss(other)
    assert len(calls) == 3 * per_input


@pytest.mark.parametrize("deactivate_vmap", [False, True])
@pytest.mark.parametrize("point_cloud", [False, True])
def test_every_trainable_parameter_gets_a_gradient(batch, point_cloud, deactivate_vmap):
    """One HDP step trains every parameter of the Guider, both critic heads and the Actor,
    their point-cloud encoders included (a graph-free encoder path would leave them None)."""
    td = _with_clouds(batch, point_cloud, seed=6)
    kw = {"point_cloud": point_cloud}
    torch.manual_seed(0)
    loss = HDPLoss(
        make_guider(**kw),
        make_actor(**kw),
        make_critic(**kw),
        eta=0.5,
        deactivate_vmap=deactivate_vmap,
    )
    out = loss(td)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    names = [n for n, p in loss.named_parameters() if p.requires_grad]
    assert any("point" in n for n in names) == point_cloud
    for name, p in loss.named_parameters():
        if not p.requires_grad:
            continue
        assert p.grad is not None, f"{name} got no gradient"
        # stacked critic heads: each head's slice must be reached, not only one of them
        per_head = p.grad.flatten(1).abs().sum(1) if "qvalue" in name else p.grad.abs().sum()[None]
        assert (per_head > 0).all(), f"{name} has a zero gradient ({per_head.tolist()})"
