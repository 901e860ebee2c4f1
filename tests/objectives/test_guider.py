"""GuiderLoss: TorchRL conformance and the ε-MSE of eq. 42."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import CON, B, make_batch, make_guider

from torchrl_hdp.objectives import GuiderLoss


def test_matches_manual_eps_mse(batch):
    guider = make_guider()
    loss = GuiderLoss(guider)
    torch.manual_seed(3)
    out = loss(batch)["loss_guider"]
    torch.manual_seed(3)
    k = guider.schedule.sample_timesteps((B,))
    z = torch.randn(B, CON)
    c_k = guider.schedule.add_noise(batch["objective_contact"], k, z)
    eps = guider.predict_noise(c_k, k, guider.condition(batch["observation"]))
    torch.testing.assert_close(out, (eps - z).pow(2).mean())


def test_set_keys_rebuilds_in_keys_and_rejects_unknown(batch):
    loss = GuiderLoss(make_guider())
    assert set(loss.in_keys) == {"observation", "objective_contact"}
    loss.set_keys(observation="obs", objective_contact=("goal", "contact"))
    assert set(loss.in_keys) == {"obs", ("goal", "contact")}
    renamed = batch.clone()
    renamed["obs"] = renamed.pop("observation")
    renamed["goal", "contact"] = renamed.pop("objective_contact")
    assert loss(renamed)["loss_guider"].isfinite()
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(not_a_key="x")


def test_no_tensordict_call_matches(batch):
    loss = GuiderLoss(make_guider())
    torch.manual_seed(1)
    ref = loss(batch)["loss_guider"]
    torch.manual_seed(1)
    val = loss(observation=batch["observation"], objective_contact=batch["objective_contact"])
    torch.testing.assert_close(val, ref)


@pytest.mark.parametrize("reduction,shape", [(None, ()), ("mean", ()), ("sum", ()), ("none", (B,))])
def test_reduction(batch, reduction, shape):
    guider = make_guider()
    torch.manual_seed(2)
    out = GuiderLoss(guider, reduction=reduction)(batch)["loss_guider"]
    assert out.shape == shape
    torch.manual_seed(2)
    per = GuiderLoss(guider, reduction="none")(batch)["loss_guider"]
    expected = {None: per.mean(), "mean": per.mean(), "sum": per.sum(), "none": per}[reduction]
    torch.testing.assert_close(out, expected)


def test_batch_dims_are_flattened():
    loss = GuiderLoss(make_guider(), reduction="none")
    td = make_batch(6).reshape(2, 3)
    assert loss(td)["loss_guider"].shape == (2, 3)


def test_state_dict_round_trip(batch):
    a, b = GuiderLoss(make_guider()), GuiderLoss(make_guider())
    b.load_state_dict(a.state_dict())
    torch.manual_seed(0)
    ra = a(batch)["loss_guider"]
    torch.manual_seed(0)
    torch.testing.assert_close(b(batch)["loss_guider"], ra)


def test_grads_and_input_unchanged(batch):
    guider = make_guider()
    loss = GuiderLoss(guider)
    before = batch.clone()
    loss(batch)["loss_guider"].backward()
    assert all(p.grad is not None for p in guider.parameters())  # shared with the module
    assert (batch == before).all()
