"""Min-max normaliser to [-1, 1] (Diffusion Policy's ``limits`` mode), fitted once."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import ActionScaling, Compose, ObservationNorm, Transform

from ..modules.policy import NORMALISED_KEY

__all__ = ["NORMALISED_KEY", "NormalisedMarker", "Normaliser"]

# NORMALISED_KEY: the entry (*batch, 1) bool that :meth:`Normaliser.env_transforms` writes on
# reset and step; ``HDPPolicy.multistep()`` (torchrl_hdp.modules, the lower layer, where it is
# defined) refuses a TensorDict without it


def _affine(x: torch.Tensor, eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-dim (lo, scale, shift) with x_n = (x - lo) * scale + shift in [-1, 1]."""
    x = x.reshape(-1, x.shape[-1]).double()
    lo, hi = x.amin(0), x.amax(0)
    const = (hi - lo) < eps
    # constant dims: unit scale, centred on the constant (x_n = 0), never divided by ~0
    scale = torch.where(const, torch.ones_like(lo), 2.0 / (hi - lo).clamp_min(eps))
    shift = torch.where(const, torch.zeros_like(lo), -torch.ones_like(lo))
    return lo.float(), scale.float(), shift.float()


class Normaliser(Transform):
    """Min-max normalisation of observations and actions to ``[-1, 1]`` per dimension.

    Fitted once on the dataset (:meth:`fit`), saved and restored with
    ``state_dict``/``load_state_dict`` (an unfitted instance accepts any fitted
    state). ``forward`` (e.g. as a replay-buffer transform, at sample time)
    normalises every ``observation_keys`` / ``action_keys`` entry present;
    :meth:`denormalise_action` maps policy outputs back. Point clouds, contact
    flags and rewards are untouched. Objective-contact positions use the map of
    the observation dims they relate to (``contact_obs_dims``, e.g. the agent's
    xy dims for Push-T), applied only where the finger's flag is 1 so that "no
    contact" stays 0; with ``contact_obs_dims=None`` contacts are left as is.
    ``inv`` is the identity so that writing to a buffer never de-normalises.
    :meth:`env_transforms` gives the same maps as TorchRL env transforms.

    Keyword Args:
        observation_keys, action_keys, contact_keys: entries to normalise.
        n_fingers: F, needed with ``contact_obs_dims`` (layout F*D + F).
        contact_obs_dims: D observation dims (shared by all fingers) or F*D.
        eps: ranges below ``eps`` count as constant.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> data = TensorDict(observation=torch.tensor([[0., 5.], [10., 5.]]),
        ...                   action=torch.tensor([[0.], [2.]]), batch_size=[2])
        >>> norm = Normaliser().fit(data)
        >>> norm(data.clone())["observation"].tolist()
        [[-1.0, 0.0], [1.0, 0.0]]
        >>> norm.denormalise_action(torch.tensor([[0.0]])).tolist()
        [[1.0]]
    """

    def __init__(
        self,
        *,
        observation_keys: Sequence[NestedKey] = ("observation", ("next", "observation")),
        action_keys: Sequence[NestedKey] = ("action", ("next", "action")),
        contact_keys: Sequence[NestedKey] = ("objective_contact", ("next", "objective_contact")),
        n_fingers: int | None = None,
        contact_obs_dims: Sequence[int] | None = None,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.observation_keys = list(observation_keys)
        self.action_keys = list(action_keys)
        self.contact_keys = list(contact_keys)
        if contact_obs_dims is not None and n_fingers is None:
            raise ValueError("contact_obs_dims needs n_fingers (the contact layout is F*D + F)")
        self.n_fingers = n_fingers
        self.contact_obs_dims = None if contact_obs_dims is None else list(contact_obs_dims)
        self.eps = eps
        for name in ("obs_lo", "obs_scale", "obs_shift", "act_lo", "act_scale", "act_shift"):
            self.register_buffer(name, torch.zeros(0))

    @property
    def fitted(self) -> bool:
        return self.obs_lo.numel() > 0 or self.act_lo.numel() > 0

    def fit(
        self,
        data: TensorDictBase | Sequence[TensorDictBase],
        *,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
    ) -> Normaliser:
        """Fit min/max on the dataset's per-step ``observation_key`` / ``action_key``."""
        tds = [data] if isinstance(data, TensorDictBase) else list(data)
        for key, prefix in ((observation_key, "obs"), (action_key, "act")):
            if all(key in td.keys(include_nested=True) for td in tds):
                x = torch.cat([td.get(key).reshape(-1, td.get(key).shape[-1]) for td in tds])
                if not torch.isfinite(x).all():
                    raise ValueError(f"Normaliser.fit: {key!r} contains NaN or inf")
                lo, scale, shift = _affine(x, self.eps)
                setattr(self, f"{prefix}_lo", lo)
                setattr(self, f"{prefix}_scale", scale)
                setattr(self, f"{prefix}_shift", shift)
        if not self.fitted:
            raise KeyError(f"Normaliser.fit: neither {observation_key!r} nor {action_key!r} found")
        return self

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for name, buf in list(self._buffers.items()):
            if prefix + name in state_dict and buf is not None:
                self._buffers[name] = torch.empty_like(state_dict[prefix + name])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ maps
    def normalise_observation(self, x: torch.Tensor) -> torch.Tensor:
        """Map observations (..., obs_dim) to [-1, 1]."""
        return (x - self.obs_lo) * self.obs_scale + self.obs_shift

    def denormalise_observation(self, x: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalise_observation`."""
        return (x - self.obs_shift) / self.obs_scale + self.obs_lo

    def normalise_action(self, x: torch.Tensor) -> torch.Tensor:
        """Map actions (..., act_dim) to [-1, 1]."""
        return (x - self.act_lo) * self.act_scale + self.act_shift

    def denormalise_action(self, x: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalise_action` (policy output -> env action)."""
        return (x - self.act_shift) / self.act_scale + self.act_lo

    def env_transforms(
        self,
        observation_keys: Sequence[NestedKey] = ("observation",),
        action_key: NestedKey = "action",
    ) -> Compose:
        """This normaliser as TorchRL env transforms, for ``TransformedEnv(env, ...)``.

        ``ObservationNorm`` maps ``observation_keys`` on reset and step (and
        their specs), ``ActionScaling`` maps the policy's normalised
        ``action_key`` back to env units on the way in (the env's action spec
        becomes the normalised one), and :class:`NormalisedMarker` writes
        ``normalised`` so a policy can tell. Put them before
        ``observation_history(T_o)``; then ``policy.multistep()`` runs in
        ``env.rollout`` and TorchRL's collectors with no wrapper.

        Example:
            >>> from tensordict import TensorDict
            >>> from torchrl.envs import TransformedEnv
            >>> from torchrl_hdp.envs.pusht import PushTEnv
            >>> episode = PushTEnv(seed=0).rollout(20)
            >>> norm = Normaliser().fit(episode)
            >>> env = TransformedEnv(PushTEnv(seed=0), norm.env_transforms())
            >>> td = env.reset()
            >>> bool(td["normalised"]), bool(td["observation"].abs().max() <= 1 + 1e-5)
            (True, True)
        """
        if not (self.obs_lo.numel() and self.act_lo.numel()):
            raise RuntimeError("env_transforms needs a Normaliser fitted on observations and "
                               "actions")
        obs = ObservationNorm(loc=(self.obs_shift - self.obs_lo * self.obs_scale).clone(),
                              scale=self.obs_scale.clone(), in_keys=list(observation_keys),
                              standard_normal=False)
        # env action = (a_n - shift) / scale + lo = a_n * (1 / scale) + (lo - shift / scale)
        act = ActionScaling(in_keys_inv=[action_key], in_keys=[],
                            loc=(self.act_lo - self.act_shift / self.act_scale).clone(),
                            scale=(1.0 / self.act_scale).clone())
        return Compose(obs, act, NormalisedMarker())

    def _contact_maps(self, width: int):
        f = self.n_fingers
        d, rem = divmod(width - f, f)
        if rem or d < 1:
            raise ValueError(f"contact width {width} does not fit F*D + F with F = {f}")
        dims = self.contact_obs_dims
        if len(dims) == d:
            dims = dims * f
        if len(dims) != f * d:
            raise ValueError(f"contact_obs_dims needs D = {d} or F*D = {f * d} entries, got "
                             f"{len(self.contact_obs_dims)}")
        idx = torch.as_tensor(dims, dtype=torch.long)
        return f, d, self.obs_lo[idx], self.obs_scale[idx], self.obs_shift[idx]

    def normalise_contact(self, c: torch.Tensor, inverse: bool = False) -> torch.Tensor:
        """Normalise (or, with ``inverse``, restore) the positions of flagged fingers."""
        if self.contact_obs_dims is None:
            return c
        f, d, lo, scale, shift = self._contact_maps(c.shape[-1])
        pos, flags = c[..., : f * d], c[..., f * d :]
        mask = flags.repeat_interleave(d, dim=-1) > 0.5
        new = (pos - shift) / scale + lo if inverse else (pos - lo) * scale + shift
        return torch.cat([torch.where(mask, new, pos), flags], -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self.fitted:
            raise RuntimeError("Normaliser used before fit() / load_state_dict()")
        keys = tensordict.keys(include_nested=True, leaves_only=True)
        if self.obs_lo.numel():
            for k in self.observation_keys:
                if k in keys:
                    tensordict.set(k, self.normalise_observation(tensordict.get(k)))
            for k in self.contact_keys:
                if k in keys:
                    tensordict.set(k, self.normalise_contact(tensordict.get(k)))
        if self.act_lo.numel():
            for k in self.action_keys:
                if k in keys:
                    tensordict.set(k, self.normalise_action(tensordict.get(k)))
        return tensordict

    def denormalise(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Inverse of ``forward`` on the same keys (in place)."""
        keys = tensordict.keys(include_nested=True, leaves_only=True)
        for k in self.observation_keys:
            if k in keys and self.obs_lo.numel():
                tensordict.set(k, self.denormalise_observation(tensordict.get(k)))
        for k in self.contact_keys:
            if k in keys and self.obs_lo.numel():
                tensordict.set(k, self.normalise_contact(tensordict.get(k), inverse=True))
        for k in self.action_keys:
            if k in keys and self.act_lo.numel():
                tensordict.set(k, self.denormalise_action(tensordict.get(k)))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        # only an env calls _reset: as an env transform this one would leave reset outputs and
        # actions in raw units; env_transforms() is the env-side version
        raise RuntimeError("Normaliser is the replay buffer's transform; in an env use "
                           "TransformedEnv(env, normaliser.env_transforms())")

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


class NormalisedMarker(Transform):
    """Writes ``normalised = True`` (*batch, 1) on reset and step, and puts it in the spec.

    Part of :meth:`Normaliser.env_transforms`: the receding-horizon executor of
    an :class:`~torchrl_hdp.HDPPolicy` (which plans in the normalised space)
    checks for it, so a policy on an env in raw units fails instead of sending
    actions in [-1, 1] to a 512 px workspace.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> env = TransformedEnv(PushTEnv(seed=0), NormalisedMarker())
        >>> env.rollout(2)["next", "normalised"].flatten().tolist()
        [True, True]
    """

    def __init__(self, key: NestedKey = NORMALISED_KEY) -> None:
        super().__init__(in_keys=[], out_keys=[key])
        self.key = key

    def _mark(self, tensordict: TensorDictBase) -> TensorDictBase:
        device = tensordict.device if tensordict.device is not None else torch.device("cpu")
        tensordict.set(self.key, torch.ones((*tensordict.batch_size, 1), dtype=torch.bool,
                                            device=device))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._mark(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._mark(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._mark(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.key] = Categorical(
            2, shape=(*observation_spec.shape, 1), dtype=torch.bool,
            device=observation_spec.device,
        )
        return observation_spec
