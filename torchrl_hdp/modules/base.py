"""What the HDP modules share: the observation encoder and the reading of its entries (Guider,
Actor, Critic); the schedule, sampler and exploration mode (Guider, Actor)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypedDict

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModuleBase
from tensordict.nn.probabilistic import interaction_type
from tensordict.utils import NestedKey
from torch import Tensor, nn

from .._checks import check_trailing, fetch
from ..diffusion import NoiseSchedule, SamplerConfig, sample
from ..diffusion.samplers import chain_steps
from .encoder import ObservationEncoder
from .planning import DenoiserPlans

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["ConditionalDiffusionModule", "DiffusionOptions", "ObservationModule",
           "ObservationOptions"]


class ObservationOptions(TypedDict, total=False):
    """The keyword options of the observation every HDP module reads (Guider, Actor, Critic).

    ``point_cloud``: condition on an object point cloud too (default ``False``);
    ``point_encoder`` / ``point_embed_dim``: its encoder (``"pointnet_hdp"``, 256);
    ``observation_key`` / ``point_cloud_key``: the TensorDict keys (``"observation"``,
    ``"point_cloud"``). The defaults live in :class:`ObservationModule` alone.

    Example:
        >>> from torchrl_hdp.modules import Critic
        >>> opts: ObservationOptions = {"point_cloud": True, "point_embed_dim": 64}
        >>> Critic(20, 2, 3, hidden_dims=(32,), **opts).encoder.point_cloud
        True
    """

    point_cloud: bool
    point_encoder: str
    point_embed_dim: int
    observation_key: NestedKey
    point_cloud_key: NestedKey


class DiffusionOptions(ObservationOptions, total=False):
    """:class:`ObservationOptions` and the sampling options the Guider and the Actor share.

    ``beta_schedule`` / ``clip_sample``: the :class:`~torchrl_hdp.diffusion.NoiseSchedule`
    (``"squaredcos_cap_v2"``, ``True``); ``sampler``: the reverse process at inference (DDPM
    over all K when ``None``); ``default_interaction_type``, ``deterministic_seed`` and
    ``generator``: the exploration mode and noise sources (see
    :class:`ConditionalDiffusionModule`). The defaults live in
    :class:`ConditionalDiffusionModule` alone.

    Example:
        >>> from torchrl_hdp.diffusion import SamplerConfig
        >>> from torchrl_hdp.modules import Guider
        >>> opts: DiffusionOptions = {"sampler": SamplerConfig("ddim", 5), "clip_sample": False}
        >>> guider = Guider(20, 3, hidden_dims=(32,), **opts)
        >>> guider.sampler.kind, guider.schedule.num_steps, guider.schedule.clip_sample
        ('ddim', 100, False)
    """

    beta_schedule: str
    clip_sample: bool
    sampler: SamplerConfig | None
    default_interaction_type: InteractionType
    deterministic_seed: int
    generator: torch.Generator | None

_DETERMINISTIC = (
    InteractionType.DETERMINISTIC, InteractionType.MODE, InteractionType.MEAN,
    InteractionType.MEDIAN,
)


class ObservationModule(TensorDictModuleBase):
    """Base of the modules conditioned on an observation window: Guider, Actor and Critic.

    Holds the :class:`ObservationEncoder` (``self.encoder``) and the keys of the
    observation and of the point cloud, and reads those entries (and the
    objective contact, for the modules that take one) from a TensorDict with
    errors that name the module and the key. The constructor builds the encoder
    for ``obs_dim``-wide frames, ``T_o`` of them, and the options of
    :class:`ObservationOptions` (their defaults are here).

    Example:
        >>> from torchrl_hdp.modules import Critic
        >>> critic = Critic(obs_dim=20, action_dim=2, contact_dim=3, T_o=2, point_cloud=True,
        ...                 hidden_dims=(32,))
        >>> isinstance(critic, ObservationModule), critic.T_o, critic.in_keys
        (True, 2, ['observation', 'point_cloud', 'objective_contact', 'action'])
    """

    encoder: ObservationEncoder
    contact_dim: int

    def __init__(
        self,
        obs_dim: int,
        T_o: int,
        *,
        point_cloud: bool = False,
        point_encoder: str = "pointnet_hdp",
        point_embed_dim: int = 256,
        observation_key: NestedKey = "observation",
        point_cloud_key: NestedKey = "point_cloud",
    ) -> None:
        super().__init__()
        self.encoder = ObservationEncoder(
            obs_dim, T_o, point_cloud=point_cloud, point_encoder=point_encoder,
            point_embed_dim=point_embed_dim,
        )
        self.observation_key = observation_key
        self.point_cloud_key = point_cloud_key

    @property
    def T_o(self) -> int:
        return self.encoder.T_o

    def _condition_keys(self, contact_key: NestedKey | None = None) -> list[NestedKey]:
        """The keys of the condition: observation, point cloud (if used) and ``contact_key``
        (if given and ``contact_dim > 0``: a module built without the contact reads none)."""
        return (
            [self.observation_key]
            + ([self.point_cloud_key] if self.encoder.point_cloud else [])
            + ([contact_key] if contact_key is not None and self.contact_dim else [])
        )

    def _read_observation(
        self, td: TensorDictBase
    ) -> tuple[torch.Size, Tensor, Tensor | None]:
        """``(batch_shape, observation, point_cloud)``, the tensors flattened to one batch dim."""
        obs_key, pc_key = self.observation_key, self.point_cloud_key
        owner = type(self).__name__
        obs = fetch(td, obs_key, owner)
        batch = check_trailing(obs, obs_key, (self.encoder.T_o, self.encoder.obs_dim), owner)
        pc = None
        if self.encoder.point_cloud:
            pc = fetch(td, pc_key, owner)
            pc_batch = check_trailing(pc, pc_key, (self.encoder.T_o, None, 3), owner, finite=True)
            self._check_batch(pc_batch, pc_key, batch)
            pc = pc.reshape(-1, *pc.shape[len(batch):])
        return batch, obs.reshape(-1, *obs.shape[len(batch):]), pc

    def _read_contact(
        self, td: TensorDictBase, key: NestedKey, batch: torch.Size, *, finite: bool
    ) -> Tensor:
        """The objective contact under ``key``, (prod(batch), contact_dim)."""
        owner = type(self).__name__
        contact = fetch(td, key, owner)
        c_batch = check_trailing(contact, key, (self.contact_dim,), owner, finite=finite)
        self._check_batch(c_batch, key, batch)
        return contact.reshape(-1, self.contact_dim)

    def _check_batch(self, got: torch.Size, key: NestedKey, batch: torch.Size) -> None:
        if got != batch:
            raise ValueError(
                f"{type(self).__name__}: {key!r} has batch shape {tuple(got)} but "
                f"{self.observation_key!r} has {tuple(batch)}"
            )


class ConditionalDiffusionModule(ObservationModule):
    """Base of :class:`Guider` and :class:`Actor`: a conditional DDPM over one key.

    The constructor builds the observation encoder (:class:`ObservationModule`)
    and the :class:`~torchrl_hdp.diffusion.NoiseSchedule` of ``num_diffusion_steps``
    steps, and holds the options of :class:`DiffusionOptions` (their defaults are
    here). Subclasses set ``self.denoiser`` and ``self.sample_shape``, and implement
    :meth:`condition_from` (reads the conditioning entries of a TensorDict and
    returns the flattened batch shape and the conditioning vector).

    Exploration: under ``set_exploration_type(RANDOM)`` (and by default, see
    ``default_interaction_type``) each call draws fresh noise from ``generator``
    (or the global RNG). Under DETERMINISTIC/MODE/MEAN the initial and per-step
    noise come from a generator seeded with ``deterministic_seed``, so the same
    input always gives the same sample (a diffusion model has no closed-form
    mode; this is its reproducible stand-in).
    """

    schedule: NoiseSchedule
    denoiser: nn.Module
    sample_shape: tuple[int, ...]

    def __init__(
        self,
        obs_dim: int,
        T_o: int,
        num_diffusion_steps: int,
        *,
        beta_schedule: str = "squaredcos_cap_v2",
        clip_sample: bool = True,
        sampler: SamplerConfig | None = None,
        default_interaction_type: InteractionType = InteractionType.RANDOM,
        deterministic_seed: int = 0,
        generator: torch.Generator | None = None,
        **observation: Unpack[ObservationOptions],
    ) -> None:
        super().__init__(obs_dim, T_o, **observation)
        self.schedule = NoiseSchedule(num_diffusion_steps, beta_schedule, clip_sample=clip_sample)
        self.sampler = sampler or SamplerConfig()
        self.default_interaction_type = InteractionType(default_interaction_type)
        self.deterministic_seed = int(deterministic_seed)
        self.generator = generator
        self.encoder_calls = 0  # counted so tests can check "once per call"
        self.plans: DenoiserPlans | None = None  # set_plan: a built-once inference path

    def set_plan(self, weights: str = "fp32", compile: bool = False, *,
                 backend: str = "inductor") -> None:
        """Sample (without gradients) through a plan of the ε-network built once, not per call.

        The plan (:class:`~torchrl_hdp.modules.planning.DenoiserPlans`) holds what no call
        changes - the step tables, ``weights`` in ``"fp32"``, ``"fp16"`` or ``"int8"``
        (:mod:`torchrl_hdp.nets.quant`), with ``compile`` the whole sampling chain as one
        ``torch.compile``d call - and is rebuilt only when the weights change.
        ``sample_from(..., grad=True)`` keeps the differentiable per-call path.

        Example:
            >>> from tensordict import TensorDict
            >>> from torchrl_hdp import Guider
            >>> guider = Guider(20, 3, hidden_dims=(32,), num_diffusion_steps=5)
            >>> guider.set_plan("fp16")
            >>> guider(TensorDict(observation=torch.randn(4, 2, 20), batch_size=[4]))[
            ...     "objective_contact"].shape, guider.plans.builds
            (torch.Size([4, 3]), 1)
        """
        self.plans = DenoiserPlans(weights, compile, backend)

    # -- what subclasses provide -------------------------------------------------
    def condition_from(self, td: TensorDictBase) -> tuple[torch.Size, Tensor]:
        raise NotImplementedError

    def predict_noise(self, x_k: Tensor, k: Tensor | int, cond: Tensor) -> Tensor:
        """ε̂(x^k, k | cond) for a flat batch (the network call of eq. 42/44/47)."""
        return self.denoiser(x_k, k, cond)

    def denoiser_for(
        self, cond: Tensor, *, grad: bool = True
    ) -> Callable[[Tensor, Tensor], Tensor]:
        """The sampler's ``(x_k, k) -> ε̂`` for a fixed condition.

        A denoiser with a ``prepare(cond, steps, num_steps)`` method (the Guider's
        :class:`~torchrl_hdp.nets.DenoisingMLP`) precomputes what does not change
        between steps; otherwise every step calls :meth:`predict_noise`. With a plan
        (:meth:`set_plan`) and ``grad=False`` the built-once plan serves the call.
        """
        prepare = getattr(self.denoiser, "prepare", None)
        if prepare is None:
            return lambda x, k: self.predict_noise(x, k, cond)
        K, steps = self.schedule.num_steps, chain_steps(self.schedule, self.sampler)
        if self.plans is not None and not grad:
            return self.plans.denoiser(self.denoiser, cond, steps, K)
        return prepare(cond, steps, K)

    # -- shared ----------------------------------------------------------------------
    def encode(self, observation: Tensor, point_cloud: Tensor | None) -> Tensor:
        self.encoder_calls += 1
        return self.encoder(observation, point_cloud)

    def _generator(self, device: torch.device) -> torch.Generator | None:
        mode = interaction_type()
        if mode is None:
            mode = self.default_interaction_type
        if mode in _DETERMINISTIC:
            return torch.Generator(device=device).manual_seed(self.deterministic_seed)
        return self.generator

    def sample_from(
        self, td: TensorDictBase, *, grad: bool = False, x_init: Tensor | None = None
    ) -> tuple[torch.Size, Tensor]:
        """Encode once, run the reverse process, return ``(batch_shape, x⁰)`` flat."""
        batch, cond = self.condition_from(td)
        B = cond.shape[0]
        if self.plans is not None and self.plans.compiles and not grad:
            # the compiled chain (set_plan(compile=True)): one call for every step
            return batch, self.plans.sample(
                self.denoiser, cond, (B, *self.sample_shape), self.schedule, self.sampler,
                generator=self._generator(cond.device), x_init=x_init, dtype=cond.dtype)
        x0 = sample(
            self.denoiser_for(cond, grad=grad),
            (B, *self.sample_shape),
            self.schedule,
            self.sampler,
            generator=self._generator(cond.device),
            x_init=x_init,
            grad=grad,
            dtype=cond.dtype,
        )
        return batch, x0
