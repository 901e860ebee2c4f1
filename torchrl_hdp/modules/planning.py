"""Built-once sampling-loop forms of the Guider's and the Actor's ε-networks, for inference.

A sampler queries the ε-network at every step with the same condition; everything that does
not depend on the call (the FiLM and first-layer step tables, fp16/int8 packed weights, a
``torch.compile``d sampling chain) is built once here and reused by every call, and rebuilt
only when the network's weights change (any parameter's storage or in-place version counter),
so an optimiser step or ``load_state_dict`` is never served stale weights.

Example:
    >>> from torchrl_hdp.nets import DenoisingMLP
    >>> net = DenoisingMLP(x_dim=3, cond_dim=5, hidden_dims=(16,))
    >>> plans = DenoiserPlans("fp32")
    >>> cond, x, k = torch.randn(2, 5), torch.randn(2, 3), torch.full((2,), 7)
    >>> eps = plans.denoiser(net, cond, range(10), 10)(x, k)
    >>> torch.allclose(eps, net(x, k, cond), atol=1e-6), plans.builds
    (True, 1)
    >>> _ = plans.denoiser(net, cond, range(10), 10)(x, k)
    >>> plans.builds  # the same weights: the plan is reused
    1
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from ..diffusion import NoiseSchedule, SamplerConfig
from ..diffusion.samplers import (
    chain_steps,
    initial_noise,
    noise_draws,
    sample,
    sampler_loop,
)
from ..distributed import batch_randn
from ..nets import ConditionalUnet1D, DenoisingMLP
from ..nets.mlp_inference import MlpPlan
from ..nets.quant import WEIGHT_FORMATS, check_weight_format
from ..nets.unet1d_inference import UnetPlan

__all__ = ["PLAN_WEIGHTS", "DenoiserPlans", "make_plan"]

#: the values of ``plan_weights`` (HDPPolicy, ``model.plan_weights``)
PLAN_WEIGHTS = WEIGHT_FORMATS


def make_plan(net: nn.Module, steps: Sequence[int], num_steps: int,
              fmt: str = "fp32") -> UnetPlan | MlpPlan:
    """The sampling-loop plan of one of our ε-networks (UNet1D or DenoisingMLP).

    >>> from torchrl_hdp.nets import DenoisingMLP
    >>> type(make_plan(DenoisingMLP(3, 5, hidden_dims=(8,)), [0, 1], 2)).__name__
    'MlpPlan'
    """
    if isinstance(net, ConditionalUnet1D):
        return UnetPlan(net, steps, num_steps, fmt)
    if isinstance(net, DenoisingMLP):
        return MlpPlan(net, steps, num_steps, fmt)
    raise TypeError(f"no sampling plan for a {type(net).__name__}: expected ConditionalUnet1D "
                    "or DenoisingMLP")


def _weights_signature(net: nn.Module) -> tuple:
    """What identifies the weights a plan was built from: storage, in-place version, dtype.

    Inference tensors (weights made under ``torch.inference_mode``) keep no version counter:
    theirs reads -1, so an in-place change of such a weight is not seen (rebuild with
    ``set_plan``)."""
    return tuple((p.data_ptr(), -1 if p.is_inference() else p._version, p.dtype, p.device)
                 for p in net.parameters())


class DenoiserPlans:
    """One net's plan for the steps a sampler visits, built once and kept while its weights stay.

    Args:
        weights: the plan's weight format (``"fp32"``, ``"fp16"``, ``"int8"``;
            :mod:`torchrl_hdp.nets.quant`).
        compile: run the whole sampling chain (every step's network and sampler update)
            as one ``torch.compile``d call (:meth:`sample`; compiled at the first call with a
            new plan, sampler or batch size): at batch 1 the eager chain is bound by the
            per-op dispatch, which the compiled one pays once. fp32 plans only
            (:attr:`compiles`): packed weights keep the eager chain.
        backend: the ``torch.compile`` backend (``"inductor"``; tests use ``"eager"``).

    ``builds`` counts the plans built (a test can check "once, not per call").

    Example:
        >>> DenoiserPlans("int4")
        Traceback (most recent call last):
        ...
        ValueError: plan_weights must be one of fp32, fp16, int8; got 'int4'
    """

    def __init__(self, weights: str = "fp32", compile: bool = False,
                 backend: str = "inductor") -> None:
        self.weights = check_weight_format(weights, "plan_weights")
        if not isinstance(compile, bool):
            raise TypeError(f"plan_compile must be True or False, got {compile!r}")
        self.compile = compile
        self.backend = backend
        self.builds = 0
        self._key: tuple | None = None
        self._plan: UnetPlan | MlpPlan | None = None
        self._chain: tuple[tuple, Callable] | None = None  # (its key, the compiled chain)

    @property
    def compiles(self) -> bool:
        """Whether :meth:`sample` runs the compiled chain: ``compile`` with fp32 weights (the
        packed fp16/int8 GEMMs are opaque to dynamo: each breaks the graph, and the broken
        chain runs slower than the eager one, 84 vs 42 ms at paper size)."""
        return self.compile and self.weights == "fp32"

    def __getstate__(self) -> dict:
        # a copy (deepcopy, pickling) keeps the options and builds its own plan: packed
        # weights and compiled code are neither copyable nor the copy's weights
        state = dict(self.__dict__)
        state.update(_key=None, _plan=None, _chain=None, builds=0)
        return state

    def __repr__(self) -> str:
        return f"DenoiserPlans(weights={self.weights!r}, compile={self.compile})"

    def plan(self, net: nn.Module, steps: Sequence[int], num_steps: int) -> UnetPlan | MlpPlan:
        """The plan for ``net`` and these steps: the kept one while the weights are the same."""
        steps = tuple(int(s) for s in steps)
        key = (id(net), steps, num_steps, _weights_signature(net))
        if key != self._key:
            with torch.no_grad():  # a plan holds no autograd graph
                self._plan = make_plan(net, steps, num_steps, self.weights)
            self._key = key
            self.builds += 1
        return self._plan

    def denoiser(self, net: nn.Module, cond: Tensor | None, steps: Sequence[int],
                 num_steps: int) -> Callable[[Tensor, Tensor], Tensor]:
        """The sampler's ``(x_k, k) -> ε̂`` for ``cond`` (no gradients: inference only)."""
        plan = self.plan(net, steps, num_steps)
        with torch.no_grad():
            part = plan.condition(cond)

        def denoise(x: Tensor, k: Tensor) -> Tensor:
            plan.check(x)
            return plan.forward(x, k, part)

        return denoise

    def sample(self, net: nn.Module, cond: Tensor | None, shape: Sequence[int],
               schedule: NoiseSchedule, config: SamplerConfig, *,
               generator: torch.Generator | None = None, x_init: Tensor | None = None,
               dtype: torch.dtype | None = None) -> Tensor:
        """x⁰ by ``config``'s chain (:func:`~torchrl_hdp.diffusion.sample`) over this plan, no
        gradients. With ``compile`` the chain is one compiled call; its noise is drawn first,
        in the chain's order, so the numbers are the eager sampler's (to float rounding)."""
        K, steps = schedule.num_steps, chain_steps(schedule, config)
        if not self.compiles:
            return sample(self.denoiser(net, cond, steps, K), shape, schedule, config,
                          generator=generator, x_init=x_init, dtype=dtype)
        plan = self.plan(net, steps, K)
        with torch.no_grad():
            part = plan.condition(cond)
            x = initial_noise(shape, schedule, x_init, generator, dtype)
            plan.check(x)
            draws = [batch_randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
                     for _ in range(noise_draws(schedule, config))]
            noise = torch.stack(draws) if draws else x.new_zeros((0, *x.shape))
            return self._compiled_chain(plan, schedule, config)(x, part, noise)

    def _compiled_chain(self, plan: UnetPlan | MlpPlan, schedule: NoiseSchedule,
                        config: SamplerConfig) -> Callable[[Tensor, object, Tensor], Tensor]:
        key = (id(plan), schedule.num_steps, schedule.beta_schedule, schedule.clip_sample,
               config.kind, config.num_inference_steps, config.eta, config.clip_sample)
        if self._chain is None or self._chain[0] != key:
            chain, body = sampler_loop(schedule, config), plan.forward

            def run(x: Tensor, part: object, noise: Tensor) -> Tensor:
                return chain(lambda x_k, k: body(x_k, k, part), x, lambda i: noise[i])

            self._chain = (key, torch.compile(run, backend=self.backend, dynamic=None))
        return self._chain[1]
