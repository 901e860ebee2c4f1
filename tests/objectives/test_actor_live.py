"""HDPActorLoss (and GuiderLoss, through the same base) runs the module itself while the
loss's parameters are its own tensors (TorchRL's per-call parameter swap would change nothing):
the same loss and gradients as the swap, and the swap again once the parameters are no longer
the module's."""

import copy

import torch
from tensordict import TensorDict

from torchrl_hdp.modules import Actor
from torchrl_hdp.objectives import HDPActorLoss


def _batch(n: int = 6) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({"observation": torch.randn(n, 2, 5, generator=g),
                       "action": torch.rand(n, 8, 2, generator=g) * 2 - 1}, [n])


def _loss_and_grads(loss: HDPActorLoss, td: TensorDict) -> tuple[torch.Tensor, list]:
    torch.manual_seed(3)
    out = loss(td)["loss_actor_bc"]
    params = [t for t in loss.actor_network_params.values(True, True) if t.requires_grad]
    grads = torch.autograd.grad(out, params)
    return out.detach(), grads


def test_live_path_equals_the_swap_and_falls_back():
    torch.manual_seed(0)
    actor = Actor(5, 2, 0, T_p=8, down_dims=(8, 16))
    loss = HDPActorLoss(actor, None, eta=0.0)
    twin = HDPActorLoss(copy.deepcopy(actor), None, eta=0.0)
    with loss._network(loss.actor_network) as net:
        assert net is actor  # the module itself
    twin.__dict__["_live"] = (twin.__dict__["_live"][0], "actor_network_params", [])  # swap
    td = _batch()
    a, ga = _loss_and_grads(loss, td)
    b, gb = _loss_and_grads(twin, td)
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    for x, y in zip(ga, gb):
        torch.testing.assert_close(x, y, atol=0, rtol=0)
    # parameters that are no longer the module's (a new TensorDictParams): the swap, and
    # the loss of those parameters, not of the module's
    params = loss.actor_network_params.clone()
    params.apply_(lambda t: t.zero_() if t.is_floating_point() and t.ndim > 1 else t)
    loss.actor_network_params = params
    with loss._network(loss.actor_network) as net:
        assert net is loss.actor_network  # the parameter-less copy, swapped in
    zeroed, _ = _loss_and_grads(loss, td)
    assert not torch.equal(zeroed, a)


def test_guider_loss_live_path_equals_the_swap():
    from torchrl_hdp.modules import Guider
    from torchrl_hdp.objectives import GuiderLoss

    torch.manual_seed(0)
    guider = Guider(5, 3, hidden_dims=(16,), num_diffusion_steps=10)
    live, swap = GuiderLoss(guider), GuiderLoss(copy.deepcopy(guider))
    swap.__dict__["_live"] = (swap.__dict__["_live"][0], "guider_network_params", [])
    td = _batch()
    td["objective_contact"] = torch.rand(6, 3) * 2 - 1
    outs = []
    for loss in (live, swap):
        torch.manual_seed(3)
        out = loss(td)["loss_guider"]
        params = [t for t in loss.guider_network_params.values(True, True) if t.requires_grad]
        outs.append((out.detach(), torch.autograd.grad(out, params)))
    torch.testing.assert_close(outs[0][0], outs[1][0], atol=0, rtol=0)
    for x, y in zip(outs[0][1], outs[1][1]):
        torch.testing.assert_close(x, y, atol=0, rtol=0)
