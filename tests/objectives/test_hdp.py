"""HDPLoss: composition, one optimiser step, target updates, key forwarding."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import make_actor, make_critic, make_guider

from torchrl_hdp.objectives import HDPLoss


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
    assert (batch == before).all()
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
