"""HDPActorLoss runs the Actor module itself while the loss's parameters are its own tensors
(TorchRL's per-call parameter swap would change nothing): the same loss and gradients as the
swap, and the swap again once the parameters are no longer the module's."""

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
    assert loss._live_network() is actor and twin._live_network() is not None
    twin.__dict__["_live_network"] = lambda: None  # this one always takes TorchRL's swap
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
    assert loss._live_network() is None
    zeroed, _ = _loss_and_grads(loss, td)
    assert not torch.equal(zeroed, a)
