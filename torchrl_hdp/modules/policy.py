"""HDPPolicy: Guider → (prompt) → Actor, executing T_a actions per plan."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.modules.tensordict_module.actors import MultiStepActorWrapper

from .._checks import check_trailing
from .actor import Actor
from .guider import Guider

__all__ = ["NORMALISED_KEY", "ChunkExecutor", "HDPPolicy", "contact_layout", "round_contact"]

#: the entry (*batch, 1) bool that ``Normaliser.env_transforms`` (``torchrl_hdp.data``) writes on
#: reset and step; :meth:`HDPPolicy.multistep` refuses a TensorDict without it (raw env units
#: would be garbage). Defined here, the lower layer, so ``modules`` never imports ``data``.
NORMALISED_KEY = "normalised"


def contact_layout(contact_dim: int, n_fingers: int | None = None) -> tuple[int, int]:
    """``(F, D)`` of a contact ``[p_1 (D), ..., p_F (D), flag_1, ..., flag_F]``.

    ``n_fingers=None`` knows the two layouts of the paper: 3 = Push-T's
    ``[x, y, flag]`` and 8 = a parallel gripper's ``[f1 xyz, f2 xyz, flag1, flag2]``.

    >>> contact_layout(3), contact_layout(8), contact_layout(6, n_fingers=2)
    ((1, 2), (2, 3), (2, 2))
    """
    if n_fingers is None:
        known = {3: 1, 8: 2}
        if contact_dim not in known:
            raise ValueError(f"contact_dim={contact_dim} is not Push-T's (3) or a gripper's (8): "
                             "pass n_fingers")
        n_fingers = known[contact_dim]
    d, rem = divmod(contact_dim - n_fingers, n_fingers)
    if rem or d < 1:
        raise ValueError(f"contact_dim={contact_dim} does not fit F*D + F with F={n_fingers}")
    return int(n_fingers), int(d)


def round_contact(contact: torch.Tensor, n_fingers: int | None = None) -> torch.Tensor:
    """The authors' hand-off (``predict_subgoal``): flags rounded to {0, 1}, positions masked.

    Each flag becomes 1 where it is above 0.5, else 0, and each finger's D
    positions are multiplied by its flag (set to 0 where it is 0). Works in the
    normalised space: our :class:`~torchrl_hdp.data.Normaliser` leaves unflagged
    positions at 0 (it maps only flagged fingers), so 0 is what the Actor saw
    for "no contact".

    >>> round_contact(torch.tensor([[0.25, -0.5, 0.75], [0.25, -0.5, 0.25]])).tolist()
    [[0.25, -0.5, 1.0], [0.0, 0.0, 0.0]]
    """
    f, d = contact_layout(contact.shape[-1], n_fingers)
    on = contact[..., f * d:] > 0.5
    pos = contact[..., : f * d]
    pos = torch.where(on.repeat_interleave(d, dim=-1), pos, torch.zeros_like(pos))
    return torch.cat([pos, on.to(contact.dtype)], dim=-1)


class ChunkExecutor(MultiStepActorWrapper):
    """TorchRL's ``MultiStepActorWrapper`` whose rollouts carry the plan in force.

    TorchRL writes back only the action chunk; here every planner output
    listed in ``plan_keys`` (default: the planner's ``out_keys`` other than the
    chunk — for :class:`HDPPolicy` ``action_plan``, ``guider_contact``,
    ``objective_contact``) is written on every step: rows that re-plan get the
    fresh value, the others keep the value carried from their previous step,
    the way the chunk itself is carried. ``replanned`` (*batch, 1) marks the
    steps where a row made a fresh plan (after an env's auto-reset too). A
    ``prompt`` is the policy's input and stays in the step's TensorDict as
    given; ``objective_contact`` is the contact the plan used.

    With ``required_key`` (``HDPPolicy.multistep()``: ``normalised``, which
    :meth:`~torchrl_hdp.data.Normaliser.env_transforms` writes), a TensorDict
    without that entry set is an error: the planner works in the normalised
    space, and raw env units in and out would be garbage.

    An unbatched (``batch_size=[]``) TensorDict runs with a leading batch of one
    (TorchRL 0.14.1's boolean mask would reject its own chunk) and the results
    are written back without it.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> guider = Guider(20, 3, hidden_dims=(32,), num_diffusion_steps=5)
        >>> planner = HDPPolicy(guider, Actor(20, 2, 3, down_dims=(32, 64)), T_a=4)
        >>> flag = torch.ones(1, dtype=torch.bool)
        >>> td = TensorDict(observation=torch.randn(2, 20), normalised=flag, is_init=flag)
        >>> out = planner.multistep()(td)
        >>> out["action"].shape, out["action_plan"].shape, out["replanned"].tolist()
        (torch.Size([2]), torch.Size([16, 2]), [True])
    """

    def __init__(
        self,
        actor: TensorDictModuleBase,
        n_steps: int | None = None,
        *,
        plan_keys: list[NestedKey] | None = None,
        replanned_key: NestedKey = "replanned",
        required_key: NestedKey | None = None,
        **kwargs,
    ) -> None:
        super().__init__(actor, n_steps, **kwargs)
        self.required_key = required_key
        if plan_keys is None:
            chunk = set(self.chunk_keys) | set(self.action_keys)
            plan_keys = [k for k in actor.out_keys if k not in chunk]
        self.plan_keys = list(plan_keys)
        self.replanned_key = replanned_key

    @property
    def out_keys(self) -> list[NestedKey]:
        keys = list(super().out_keys)
        return keys + [k for k in [*self.plan_keys, self.replanned_key] if k not in keys]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.required_key is not None:
            flag = tensordict.get(self.required_key, None)
            if flag is None or not bool(flag.all()):
                raise RuntimeError(
                    f"this policy plans in the normalised space but the TensorDict has no "
                    f"{self.required_key!r} = True entry: the env is in raw units. Wrap it in "
                    f"TransformedEnv(env, Compose(normaliser.env_transforms(), "
                    f"observation_history(T_o))), or use EnvPolicy(planner, normaliser), or "
                    f"multistep(require_normalised=False) if the env already speaks the "
                    f"normalised units"
                )
        if tensordict.batch_dims:
            return self._forward_batched(tensordict)
        batched = self._forward_batched(tensordict.unsqueeze(0).to_tensordict())
        for key, value in batched.items(True, True):
            if key == self.init_key:
                continue
            tensordict.set(key, value.squeeze(0))
        return tensordict

    def _forward_batched(self, tensordict: TensorDictBase) -> TensorDictBase:
        outputs: list[TensorDictBase] = []
        handle = self.actor.register_forward_hook(lambda _m, _a, out: outputs.append(out))
        try:
            tensordict = super().forward(tensordict)
        finally:
            handle.remove()
        shape = tensordict.shape
        # TorchRL resets the counter of the rows it re-plans, then counts this step
        fresh = (tensordict.get(self.counter_key) == 1).reshape(shape)
        tensordict.set(self.replanned_key, fresh.reshape(*shape, 1))
        if not outputs:
            return tensordict
        out = outputs[-1]
        for key in self.plan_keys:
            value = out.get(key, None)
            if value is None:
                continue
            value = value.reshape(-1, *value.shape[out.batch_dims:])
            if value.shape[0] != int(fresh.sum()):
                raise RuntimeError(f"ChunkExecutor: the planner returned {value.shape[0]} rows "
                                   f"of {key!r} but {int(fresh.sum())} rows re-planned")
            full = tensordict.get(key, None)
            if full is None or full.shape != (*shape, *value.shape[1:]):
                fill = float("nan") if value.is_floating_point() else 0
                full = torch.full((*shape, *value.shape[1:]), fill, dtype=value.dtype,
                                  device=value.device)
            else:
                full = full.clone()
            full[fresh] = value.to(full.device)
            tensordict.set(key, full)
        return tensordict


class HDPPolicy(TensorDictModuleBase):
    """The hierarchical planner: objective contact, then an action chunk toward it.

    One call: the Guider predicts C_t into ``guider_contact``; if a ``prompt``
    entry is present, its finite rows replace the Guider's contact (a row of
    NaN means "no prompt for this sample"); the contact actually used is written
    to ``objective_contact``. With ``round_contacts`` (default) the Guider's
    sample is handed over the way the Actor saw contacts in training (the
    authors' ``predict_subgoal``, :func:`round_contact`): flags rounded to
    {0, 1}, unflagged positions 0; ``guider_contact`` keeps the raw sample and
    prompts keep their own flags; the Actor predicts the whole chunk into
    ``action_plan`` (*batch, T_p, A), and the T_a actions to execute,
    ``action_plan[..., T_o−1 : T_o−1+T_a, :]`` (Diffusion Policy's indices),
    go to ``action_chunk`` (*batch, T_a, A). With ``guider=None`` (no-OC /
    Diffusion Policy) the Actor is called on the observation alone.
    ``guider_samples=k`` (default 1, the paper's single draw) hands over the medoid of k
    Guider samples instead: a mode of the contact distribution (not in the paper).

    Planning speed (same maths): both ε-networks sample through a plan built once, not per
    call (:meth:`~torchrl_hdp.modules.base.ConditionalDiffusionModule.set_plan`: the step
    tables and packed weights, rebuilt only when the weights change). ``plan_weights``
    (``"fp32"`` default, ``"fp16"``, ``"int8"``; :mod:`torchrl_hdp.nets.quant`) is the format
    of the Actor's UNet weights, whose traffic bounds a batch-1 step; the Guider's MLP stays
    fp32 (its weights sit in cache, and the packed kernels lose at one row).
    ``plan_compile=True`` runs each module's whole sampling chain as one ``torch.compile``d
    (inductor) call, compiled at the first call with new weights or a new batch size (minutes
    on a small CPU; benchmarks/results/planning.md).

    For an environment, :meth:`multistep` wraps the planner in TorchRL's
    :class:`~torchrl.modules.MultiStepActorWrapper`: it plans once every T_a
    steps and feeds ``action`` one step at a time (the env needs an
    ``InitTracker`` transform, and a ``CatFrames(T_o, dim=-2)`` on the
    observation keys for the history); every step of the rollout carries the
    plan in force (``action_plan``, ``guider_contact``, ``objective_contact``,
    ``replanned``). Use the EMA weights for inference.

    Example:
        >>> from tensordict import TensorDict
        >>> guider = Guider(20, 3, hidden_dims=(32,), num_diffusion_steps=5)
        >>> actor = Actor(20, 2, 3, down_dims=(32, 64))
        >>> policy = HDPPolicy(guider, actor, T_a=8)
        >>> out = policy(TensorDict({"observation": torch.randn(2, 2, 20)}, [2]))
        >>> out["action_chunk"].shape, out["objective_contact"].shape
        (torch.Size([2, 8, 2]), torch.Size([2, 3]))
    """

    def __init__(
        self,
        guider: Guider | None,
        actor: Actor,
        T_a: int = 8,
        *,
        prompt_key: NestedKey = "prompt",
        guider_contact_key: NestedKey = "guider_contact",
        plan_key: NestedKey = "action_plan",
        chunk_key: NestedKey = "action_chunk",
        round_contacts: bool = True,
        n_fingers: int | None = None,
        guider_samples: int = 1,
        plan_weights: str = "fp32",
        plan_compile: bool = False,
    ) -> None:
        super().__init__()
        if int(guider_samples) < 1:
            raise ValueError(f"guider_samples must be >= 1, got {guider_samples}")
        self.guider_samples = int(guider_samples)
        if guider is None and actor.contact_dim:
            raise ValueError("an Actor conditioned on a contact (contact_dim > 0) needs a Guider")
        if guider is not None and guider.contact_dim != actor.contact_dim:
            raise ValueError(
                f"Guider predicts contact_dim={guider.contact_dim} but the Actor expects "
                f"contact_dim={actor.contact_dim}"
            )
        if not 1 <= T_a <= actor.T_p - actor.T_o + 1:
            raise ValueError(
                f"T_a must lie in [1, T_p - T_o + 1] = [1, {actor.T_p - actor.T_o + 1}], got {T_a}"
            )
        self.guider = guider
        self.actor = actor
        self.plan_weights, self.plan_compile = plan_weights, plan_compile
        actor.set_plan(plan_weights, plan_compile)
        if guider is not None:
            guider.set_plan("fp32", plan_compile)
        self.round_contacts = bool(round_contacts)
        self.n_fingers = None
        if guider is not None and round_contacts:
            self.n_fingers = contact_layout(guider.contact_dim, n_fingers)[0]
        self.T_a = int(T_a)
        self.prompt_key = prompt_key
        self.guider_contact_key = guider_contact_key
        self.plan_key = plan_key
        self.chunk_key = chunk_key
        in_keys = list(actor.in_keys)
        if guider is not None:
            in_keys = list(dict.fromkeys(guider.in_keys + [k for k in in_keys
                                                           if k != actor.contact_key]))
        self.in_keys = in_keys
        self.out_keys = [plan_key, chunk_key] + (
            [guider_contact_key, actor.contact_key] if guider is not None else []
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        actor = self.actor
        if self.guider is not None:
            contact, handed = self._guider_contact(tensordict)
            tensordict.set(self.guider_contact_key, contact)
            contact = handed
            prompt = tensordict.get(self.prompt_key, None)
            if prompt is not None:
                check_trailing(prompt, self.prompt_key, (actor.contact_dim,), "HDPPolicy")
                use = torch.isfinite(prompt).all(-1, keepdim=True)
                _check_prompt_rows(prompt, use)
                contact = torch.where(use, prompt.to(contact.dtype), contact)
            tensordict.set(actor.contact_key, contact)
        batch, plan = actor.sample_from(tensordict)
        plan = plan.reshape(*batch, actor.T_p, actor.action_dim)
        start = actor.T_o - 1
        tensordict.set(self.plan_key, plan)
        tensordict.set(self.chunk_key, plan[..., start:start + self.T_a, :])
        return tensordict

    def _guider_contact(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The Guider's raw sample and the contact handed to the Actor (rounded and masked with
        ``round_contacts``). With ``guider_samples = k > 1``: k samples per observation and the
        medoid of their handed-over forms (the one with the least summed distance to the others),
        a mode of the Guider's distribution rather than one draw."""
        k = self.guider_samples
        if k == 1:
            batch, raw = self.guider.sample_from(tensordict)
            raw = raw.reshape(*batch, -1)
            return raw, round_contact(raw, self.n_fingers) if self.round_contacts else raw
        batch = tensordict.batch_size
        obs = tensordict.select(*self.guider.in_keys).reshape(-1)
        n = obs.shape[0]
        _, raw = self.guider.sample_from(obs.expand(k, n).reshape(k * n))
        raw = raw.reshape(k, n, -1).transpose(0, 1)  # (n, k, D)
        handed = round_contact(raw, self.n_fingers) if self.round_contacts else raw
        pick = torch.cdist(handed, handed).sum(-1).argmin(-1)  # (n,)
        rows = torch.arange(n, device=raw.device)
        return raw[rows, pick].reshape(*batch, -1), handed[rows, pick].reshape(*batch, -1)

    def multistep(
        self, action_key: NestedKey = "action", init_key: NestedKey = "is_init", *,
        require_normalised: bool = True,
    ) -> ChunkExecutor:
        """This planner inside TorchRL's receding-horizon executor (T_a actions per plan).

        The env must normalise (``TransformedEnv(env, Compose(normaliser.env_transforms(),
        observation_history(T_o)))``): a TensorDict without the ``normalised``
        entry is an error unless ``require_normalised=False``.

        >>> guider = Guider(20, 3, hidden_dims=(32,), num_diffusion_steps=5)
        >>> policy = HDPPolicy(guider, Actor(20, 2, 3, down_dims=(32, 64)), T_a=4)
        >>> type(policy.multistep()).__name__
        'ChunkExecutor'
        """
        return ChunkExecutor(
            self, n_steps=self.T_a, action_keys=[action_key], chunk_keys=[self.chunk_key],
            init_key=init_key, required_key=NORMALISED_KEY if require_normalised else None,
        )


def _check_prompt_rows(prompt: torch.Tensor, use: torch.Tensor) -> None:
    """A prompt row is all finite (a prompt) or all NaN (none); a mix is an error naming it."""
    partial = ~use.squeeze(-1) & torch.isfinite(prompt).any(-1)
    if bool(partial.any()):
        idx = tuple(int(i) for i in partial.nonzero()[0])
        raise ValueError(
            f"prompt row {idx} is partly NaN ({prompt[idx].tolist()}): a row is either a full "
            f"contact (finite numbers) or all NaN (no prompt: the Guider's contact is used)"
        )
