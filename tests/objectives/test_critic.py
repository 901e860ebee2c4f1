"""HDPCriticLoss: TorchRL conformance, the target of eq. 49 and eq. 433 by hand."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import ACT, CON, T_P, B, make_batch, make_critic
from torchrl.objectives import SoftUpdate

from torchrl_hdp.objectives import HDPCriticLoss


def _loss(**kw) -> HDPCriticLoss:
    loss = HDPCriticLoss(make_critic(), **kw)
    loss._updater = SoftUpdate(loss, tau=0.005)  # silence the "no target updater" warning
    return loss


def _constant_heads(params, values):
    """Make every head output a constant: zero the last layer, set its bias."""
    last_w = [k for k in params.keys(True, True) if k[-1] == "weight"][-1]
    last_b = last_w[:-1] + ("bias",)
    params.get(last_w).data.zero_()
    params.get(last_b).data.copy_(torch.tensor(values).reshape(-1, 1))


def test_target_by_hand():
    loss = _loss(gamma=0.9)
    td = make_batch(3, noise_level=False)
    td["next", "reward"] = torch.tensor([[10.0], [0.0], [2.0]])
    td["next", "reached"] = torch.tensor([[True], [False], [False]])
    _constant_heads(loss.target_qvalue_network_params, [1.0, 3.0])  # Q'_1 = 1, Q'_2 = 3
    _constant_heads(loss.qvalue_network_params, [0.5, -1.0])  # Q_1 = 0.5, Q_2 = -1
    out = HDPCriticLoss.forward(loss, td)  # same as loss(td)
    # y = r + (1 - d) γ min(Q'_1, Q'_2) = [10, 0.9, 2.9]
    y = torch.tensor([10.0, 0.9, 2.9])
    torch.testing.assert_close(out["target_value"], y.mean())
    per = (0.5 - y) ** 2 + (-1.0 - y) ** 2
    torch.testing.assert_close(out["loss_qvalue"], per.mean())
    torch.testing.assert_close(out["q_value"], torch.tensor(-0.25))
    torch.testing.assert_close(out["td_error"], ((0.5 - y).abs() + (-1 - y).abs()).mean() / 2)


def test_major_noise_regresses_to_zero():  # eq. 433
    loss = _loss(gamma=0.9)
    td = make_batch(3, noise_level=False)
    td["next", "reward"] = torch.tensor([[10.0], [0.0], [10.0]])
    td["next", "reached"] = torch.tensor([[True], [False], [True]])
    td["noise_level"] = torch.tensor([0, 1, 2])  # clean, minor, major
    _constant_heads(loss.target_qvalue_network_params, [1.0, 3.0])
    _constant_heads(loss.qvalue_network_params, [0.5, -1.0])
    out = _loss(gamma=0.9, reduction="none")  # SoftUpdate's init_ copies: load after it
    out.load_state_dict(loss.state_dict())
    per = out(td)["loss_qvalue"]
    y = torch.tensor([10.0, 0.9, 0.0])
    torch.testing.assert_close(per, (0.5 - y) ** 2 + (-1.0 - y) ** 2)
    td.set_("noise_level", torch.full((3,), 2))
    torch.testing.assert_close(loss(td)["target_value"], torch.tensor(0.0))


def test_twins_are_distinct_and_list_accepted():
    loss = _loss()
    w = [v for k, v in loss.qvalue_network_params.items(True, True) if k[-1] == "weight"][0]
    assert w.shape[0] == 2 and not torch.equal(w[0], w[1])
    loss2 = HDPCriticLoss([make_critic(), make_critic()])
    assert loss2.num_qvalue_nets == 2


def test_set_keys_and_unknown(batch):
    loss = _loss()
    assert ("next", "reward") in loss.in_keys and ("next", "action") in loss.in_keys
    loss.set_keys(reward="r", observation="obs", noise_level="nl")
    assert ("next", "r") in loss.in_keys and "obs" in loss.in_keys
    assert ("next", "observation") not in loss.in_keys
    td = batch.clone()
    td["obs"] = td.pop("observation")
    td["next", "obs"] = td["next"].pop("observation")
    td["next", "r"] = td["next"].pop("reward")
    td["nl"] = td.pop("noise_level")
    assert loss(td)["loss_qvalue"].isfinite()
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(foo="bar")


def test_no_tensordict_call_matches(batch):
    loss = _loss()
    ref = loss(batch)
    kwargs = {
        "_".join(k) if isinstance(k, tuple) else k: batch.get(k)
        for k in loss.in_keys
        if k in batch.keys(True)
    }
    vals = loss(**kwargs)
    assert len(vals) == len(loss.out_keys)
    for key, val in zip(loss.out_keys, vals):
        torch.testing.assert_close(val, ref[key])


@pytest.mark.parametrize("reduction", [None, "mean", "sum", "none"])
def test_reduction(batch, reduction):
    loss = _loss(reduction=reduction)
    per = _loss(reduction="none")
    per.load_state_dict(loss.state_dict())
    p = per(batch)["loss_qvalue"]
    assert p.shape == (B,)
    out = loss(batch)["loss_qvalue"]
    expected = {None: p.mean(), "mean": p.mean(), "sum": p.sum(), "none": p}[reduction]
    torch.testing.assert_close(out, expected)


def test_state_dict_round_trip(batch):
    a, b = _loss(), _loss()
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(a(batch)["loss_qvalue"], b(batch)["loss_qvalue"])


def test_vmap_on_off_equal(batch):
    a, b = _loss(), _loss(deactivate_vmap=True)
    b.load_state_dict(a.state_dict())
    ra, rb = a(batch), b(batch)
    for key in a.out_keys:
        torch.testing.assert_close(ra[key], rb[key])


def test_targets_get_no_grad_and_input_unchanged(batch):
    loss = _loss()
    before = batch.clone()
    loss(batch)["loss_qvalue"].backward()
    assert all(p.grad is not None for p in loss.qvalue_network_params.values(True, True))
    for t in loss.target_qvalue_network_params.values(True, True):
        assert t.grad is None and not t.requires_grad
    # TorchRL's convention: the per-sample TD error is added, nothing else changes
    assert (batch.exclude("td_error") == before).all()


def test_soft_update_moves_targets_by_tau(batch):
    loss = HDPCriticLoss(make_critic())
    updater = SoftUpdate(loss, tau=0.005)
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(torch.randn_like(p))
    src = loss.qvalue_network_params.detach().clone()
    tgt = loss.target_qvalue_network_params.clone()
    updater.step()
    expected = tgt.apply(lambda t, s: t + 0.005 * (s - t), src)
    torch.testing.assert_close(loss.target_qvalue_network_params.to_dict(), expected.to_dict())


def test_bad_inputs(batch):
    loss = _loss()
    bad = batch.clone()
    bad["next", "objective_contact"] = torch.zeros(B, CON + 2)
    with pytest.raises(ValueError, match="objective_contact"):
        loss(bad)
    bad = batch.clone()
    bad["action"] = torch.zeros(B, 2, ACT)  # fewer than T_o - 1 + T_r actions
    with pytest.raises(ValueError, match="action"):
        loss(bad)
    bad = batch.clone()
    bad["next", "reward"][1] = float("inf")
    with pytest.raises(ValueError, match="reward"):
        loss(bad)
    assert T_P >= 5
