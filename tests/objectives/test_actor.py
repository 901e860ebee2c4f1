"""HDPActorLoss: conformance, η = 0 = diffusion BC, oneshot vs iterative, frozen critic."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import ACT, CON, T_P, B, make_actor, make_batch, make_critic
from torchrl.objectives import SoftUpdate

from torchrl_hdp.objectives import HDPActorLoss, HDPCriticLoss


def _critic_loss() -> HDPCriticLoss:
    loss = HDPCriticLoss(make_critic())
    loss._updater = SoftUpdate(loss, tau=0.005)
    return loss


def _count_calls(actor):
    calls = {"n": 0}
    orig = actor.predict_noise

    def counted(*a, **k):
        calls["n"] += 1
        return orig(*a, **k)

    actor.predict_noise = counted
    return calls


def test_eta_zero_is_plain_diffusion_bc(batch):
    actor = make_actor()
    critic_loss = _critic_loss()
    critic_loss.qvalues = lambda *a, **k: (_ for _ in ()).throw(AssertionError("critic called"))
    loss = HDPActorLoss(actor, critic_loss, eta=0.0)
    torch.manual_seed(5)
    out = loss(batch)
    torch.manual_seed(5)
    k = actor.schedule.sample_timesteps((B,))
    z = torch.randn(B, T_P, ACT)
    a_k = actor.schedule.add_noise(batch["action"], k, z)
    cond = actor.condition(batch["observation"], contact=batch["objective_contact"])
    eps = actor.predict_noise(a_k, k, cond)
    torch.testing.assert_close(out["loss_actor_bc"], (eps - z).pow(2).mean())
    assert out["loss_actor_q"] == 0


@pytest.mark.parametrize("denoising,calls", [("oneshot", 1), ("iterative", 1 + 5)])
def test_network_calls_and_bc_term_independent_of_eta(batch, denoising, calls):
    actor = make_actor()
    counter = _count_calls(actor)
    loss = HDPActorLoss(actor, _critic_loss(), eta=1e-3, denoising=denoising)
    torch.manual_seed(1)
    out = loss(batch)
    assert counter["n"] == calls  # oneshot: one network call (eq. 47); iterative: 1 + K
    loss.eta = 0.0  # schedulable buffer, set in place
    assert float(loss.eta) == 0.0
    torch.manual_seed(1)
    torch.testing.assert_close(loss(batch)["loss_actor_bc"], out["loss_actor_bc"])
    assert out["loss_actor_q"].requires_grad


def test_q_term_value_oneshot(batch):
    actor, critic_loss = make_actor(), _critic_loss()
    loss = HDPActorLoss(actor, critic_loss, eta=0.5, reduction="none")
    torch.manual_seed(2)
    out = loss(batch)
    torch.manual_seed(2)
    k = actor.schedule.sample_timesteps((B,))
    z = torch.randn(B, T_P, ACT)
    i = int(torch.randint(2, ()).item())
    j = 1 - i
    a_k = actor.schedule.add_noise(batch["action"], k, z)
    cond = actor.condition(batch["observation"], contact=batch["objective_contact"])
    a0 = actor.schedule.predict_x0(a_k, k, actor.predict_noise(a_k, k, cond)).clamp(-1, 1)
    q = critic_loss.qvalues(
        {
            "observation": batch["observation"],
            "point_cloud": None,
            "objective_contact": batch["objective_contact"],
            "action": a0,
        },
        critic_loss.qvalue_network_params.detach(),
    )
    torch.testing.assert_close(out["loss_actor_q"], -0.5 * q[i] / q[j].abs().mean())


def test_gradient_isolation(batch):
    actor, critic_loss = make_actor(), _critic_loss()
    for denoising in ("oneshot", "iterative"):
        loss = HDPActorLoss(actor, critic_loss, eta=1.0, denoising=denoising)
        actor.zero_grad()
        out = loss(batch)
        out["loss_actor_q"].backward()
        grads = [p.grad for p in actor.parameters() if p.grad is not None]
        assert grads and any(g.abs().sum() > 0 for g in grads)
        for p in critic_loss.qvalue_network_params.values(True, True):
            assert p.grad is None
        for p in critic_loss.target_qvalue_network_params.values(True, True):
            assert p.grad is None
    # and the critic loss gives nothing to the actor
    actor.zero_grad(set_to_none=True)
    critic_loss(batch)["loss_qvalue"].backward()
    assert all(p.grad is None for p in actor.parameters())


def test_holds_the_critic_loss_params(batch):
    actor, critic_loss = make_actor(), _critic_loss()
    loss = HDPActorLoss(actor, critic_loss, eta=1.0)
    assert loss.critic_loss is critic_loss
    # held as a sub-module (saved with it) but never listed among its parameters
    qkeys = [k for k in loss.state_dict() if "qvalue" in k]
    assert qkeys and all(k.startswith("critic_loss.") for k in qkeys)
    ids = {id(p) for p in loss.parameters()}
    assert ids == {id(p) for p in actor.parameters()}
    assert not ids & {id(p) for p in critic_loss.parameters()}
    torch.manual_seed(0)
    q0 = loss(batch)["q_actor"]
    with torch.no_grad():  # an optimiser step on the critic is seen by the actor loss
        for p in critic_loss.qvalue_network_params.values(True, True):
            p.add_(0.1)
    torch.manual_seed(0)
    assert loss(batch)["q_actor"] != q0


def test_set_keys_and_unknown(batch):
    loss = HDPActorLoss(make_actor(), _critic_loss())
    assert set(loss.in_keys) == {"observation", "objective_contact", "action"}
    loss.set_keys(action="act")
    assert "act" in loss.in_keys and "action" not in loss.in_keys
    td = batch.clone()
    td["act"] = td.pop("action")
    assert loss(td)["loss_actor_bc"].isfinite()
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(nope=1)


def test_no_tensordict_call_matches(batch):
    loss = HDPActorLoss(make_actor(), _critic_loss())
    torch.manual_seed(4)
    ref = loss(batch)
    torch.manual_seed(4)
    vals = loss(**{k: batch.get(k) for k in loss.in_keys})
    for key, val in zip(loss.out_keys, vals):
        torch.testing.assert_close(val, ref[key])


@pytest.mark.parametrize("reduction", [None, "mean", "sum", "none"])
def test_reduction(batch, reduction):
    actor, critic_loss = make_actor(), _critic_loss()
    torch.manual_seed(6)
    per = HDPActorLoss(actor, critic_loss, reduction="none")(batch)
    torch.manual_seed(6)
    out = HDPActorLoss(actor, critic_loss, reduction=reduction)(batch)
    for key in ("loss_actor_bc", "loss_actor_q"):
        assert per[key].shape == (B,)
        p = per[key]
        expected = {None: p.mean(), "mean": p.mean(), "sum": p.sum(), "none": p}[reduction]
        torch.testing.assert_close(out[key], expected)


def test_state_dict_round_trip(batch):
    critic_loss = _critic_loss()
    a = HDPActorLoss(make_actor(), critic_loss, eta=0.3)
    b = HDPActorLoss(make_actor(), critic_loss)
    b.load_state_dict(a.state_dict())
    assert float(b.eta) == pytest.approx(0.3)
    torch.manual_seed(0)
    ra = a(batch)
    torch.manual_seed(0)
    rb = b(batch)
    for key in a.out_keys:
        torch.testing.assert_close(ra[key], rb[key])


def test_vmap_on_off_equal(batch):
    actor = make_actor()
    on = _critic_loss()
    off = HDPCriticLoss(make_critic(), deactivate_vmap=True)
    SoftUpdate(off, tau=0.005)
    off.load_state_dict(on.state_dict())
    torch.manual_seed(0)
    ra = HDPActorLoss(actor, on, eta=1.0)(batch)
    torch.manual_seed(0)
    rb = HDPActorLoss(actor, off, eta=1.0)(batch)
    for key in ("loss_actor_q", "q_actor"):
        torch.testing.assert_close(ra[key], rb[key])


def test_input_unchanged(batch):
    before = batch.clone()
    for d in ("oneshot", "iterative"):
        HDPActorLoss(make_actor(), _critic_loss(), denoising=d)(batch)
    assert (batch == before).all()


def test_no_oc_actor_and_bare_critic():
    actor = make_actor(contact_dim=0)
    loss = HDPActorLoss(actor, make_critic(contact_dim=0), eta=1.0)
    assert set(loss.in_keys) == {"observation", "action"}
    td = make_batch().exclude("objective_contact")
    out = loss(td)
    out["loss_actor_q"].backward()
    assert out["loss_actor_q"].isfinite()


def test_bad_arguments():
    """(Bad entries: test_loss_contract.test_bad_entries_are_named.)"""
    critic_loss = _critic_loss()
    with pytest.raises(ValueError, match="T_r"):
        HDPActorLoss(make_actor(), critic_loss, T_r=T_P + 1)
    with pytest.raises(ValueError, match="T_r"):
        HDPActorLoss(make_actor(), critic_loss, T_r=3)  # differs from the critic's
    with pytest.raises(ValueError, match="contact_dim"):
        HDPActorLoss(make_actor(contact_dim=CON + 1), critic_loss)
    with pytest.raises(ValueError, match="denoising"):
        HDPActorLoss(make_actor(), critic_loss, denoising="bogus")
