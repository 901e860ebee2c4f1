"""Replay-buffer transforms: contact labelling at write time, action noise at sample time."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from .._rotation import unit_quat_to_matrix
from ..distributed import batch_rand, batch_randn
from .contacts import phased_objective_contacts

__all__ = ["PhasedContacts", "ActionNoise", "ObjectPointCloud", "label_episode"]


#: Where the contact labels go: C_t, C'_{t+T_r}, reward and reached (DESIGN.md's contract).
#: ``reached`` (r == R, the official ``done``) has its own key: TorchRL's ``("next", "done")``
#: keeps the env's meaning and is never overwritten.
LABEL_KEYS: tuple[NestedKey, ...] = (
    "objective_contact",
    ("next", "objective_contact"),
    ("next", "reward"),
    ("next", "reached"),
)


def _episode_slices(td: TensorDictBase, episode_key: NestedKey | None) -> list[slice]:
    """Consecutive runs of equal ``episode_key`` values (the whole td if absent)."""
    n = td.shape[0]
    if episode_key is None or episode_key not in td.keys(include_nested=True):
        return [slice(0, n)]
    ep = td.get(episode_key).reshape(n, -1)[:, 0]
    cut = torch.nonzero(ep[1:] != ep[:-1]).flatten() + 1
    bounds = [0, *cut.tolist(), n]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]


def label_episode(
    td: TensorDictBase,
    *,
    fingers_key: NestedKey = "fingers",
    in_contact_key: NestedKey = "in_contact",
    object_pose_key: NestedKey = "object_pose",
    contact_points_key: NestedKey | None = None,
    out_keys: Sequence[NestedKey] = LABEL_KEYS,
    episode_name: str = "episode",
    **kwargs,
) -> TensorDictBase:
    """Write objective contacts, next contacts, reward and reached into an episode td (in place).

    ``td`` has batch ``(N,)``; ``kwargs`` go to
    :func:`~torchrl_hdp.data.contacts.phased_objective_contacts`. Rewards and
    ``reached`` flags are written with a trailing singleton dim (TorchRL convention).
    Errors name ``episode_name`` and the missing/bad key.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict(fingers=torch.zeros(5, 1, 2),
        ...                 in_contact=torch.zeros(5, 1, dtype=torch.bool),
        ...                 object_pose=torch.zeros(5, 3), batch_size=[5])
        >>> out = label_episode(td, T_r=2, R=10.0, tau_l=1.0, tau_r=0.1, tau_f=1.0)
        >>> out["next", "reward"].shape
        torch.Size([5, 1])
    """
    if td.batch_dims != 1:
        raise ValueError(f"{episode_name}: expected an episode td with batch (N,), got {td.shape}")
    arrays = {}
    for name, key in (
        ("fingers", fingers_key),
        ("in_contact", in_contact_key),
        ("object_pose", object_pose_key),
        ("contact_points", contact_points_key),
    ):
        if key is None:
            continue
        if key not in td.keys(include_nested=True):
            raise KeyError(f"{episode_name}: missing key {key!r} needed for the contact labels")
        arrays[name] = td.get(key).detach().cpu().numpy()
    try:
        lab = phased_objective_contacts(
            arrays["fingers"],
            arrays["in_contact"],
            arrays["object_pose"],
            contact_points=arrays.get("contact_points"),
            **kwargs,
        )
    except ValueError as err:
        raise ValueError(f"{episode_name}: {err}") from err
    k_c, k_nc, k_r, k_d = out_keys
    dev = td.device
    td.set(k_c, torch.as_tensor(lab.objective_contact, device=dev))
    td.set(k_nc, torch.as_tensor(lab.next_objective_contact, device=dev))
    td.set(k_r, torch.as_tensor(lab.reward, device=dev).unsqueeze(-1))
    td.set(k_d, torch.as_tensor(lab.done, device=dev).unsqueeze(-1))
    return td


class PhasedContacts(Transform):
    """Label episodes with phased objective contacts when they are written (``inv``).

    Appended to a replay buffer, ``rb.extend(episode_td)`` runs Algorithm 1 once
    per episode (batch ``(N,)``) and stores ``objective_contact``,
    ``("next", "objective_contact")``, ``("next", "reward")`` (N, 1) and
    ``("next", "reached")`` (N, 1): the macro-transition reaches its objective
    contact (r == R), after which the critic does not bootstrap. TorchRL's
    ``("next", "done")`` / ``terminated`` / ``truncated`` are left as the env
    wrote them. If the extended td holds several episodes, the
    ``episode_key`` entry splits them (consecutive equal values). ``forward``
    (sampling) is the identity.

    Keyword Args:
        T_r, R, tau_l, tau_r, tau_f, scheme, final_contact, quat_order: see
            :func:`~torchrl_hdp.data.contacts.phased_objective_contacts`.
        fingers_key, in_contact_key, object_pose_key, contact_points_key: input keys.
        out_keys: the four output keys, in the order above.
        episode_key: key that separates episodes in one ``extend`` (default "episode").

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.append_transform(PhasedContacts(T_r=2, R=10.0, tau_l=1.0, tau_r=0.1, tau_f=1.0))
        >>> ep = TensorDict(fingers=torch.zeros(5, 1, 2),
        ...                 in_contact=torch.ones(5, 1, dtype=torch.bool),
        ...                 object_pose=torch.zeros(5, 3), batch_size=[5])
        >>> _ = rb.extend(ep)
        >>> rb[:]["objective_contact"].shape
        torch.Size([5, 3])
    """

    def __init__(self, *, T_r: int, R: float, tau_l: float, tau_r: float, tau_f: float,
                 scheme: str = "phased", final_contact: bool = False, quat_order: str = "xyzw",
                 fingers_key: NestedKey = "fingers", in_contact_key: NestedKey = "in_contact",
                 object_pose_key: NestedKey = "object_pose",
                 contact_points_key: NestedKey | None = None,
                 out_keys: Sequence[NestedKey] = LABEL_KEYS,
                 episode_key: NestedKey | None = "episode") -> None:
        in_keys = [fingers_key, in_contact_key, object_pose_key]
        if contact_points_key is not None:
            in_keys.append(contact_points_key)
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=in_keys, out_keys_inv=list(out_keys))
        if len(out_keys) != 4:
            raise ValueError(f"out_keys must name 4 entries, got {out_keys!r}")
        self.label_kwargs = dict(T_r=T_r, R=R, tau_l=tau_l, tau_r=tau_r, tau_f=tau_f, scheme=scheme,
                                 final_contact=final_contact, quat_order=quat_order)
        self.keys = dict(fingers_key=fingers_key, in_contact_key=in_contact_key,
                         object_pose_key=object_pose_key, contact_points_key=contact_points_key,
                         out_keys=tuple(out_keys))
        self.episode_key = episode_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._inv_call(tensordict.clone(recurse=False))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        slices = _episode_slices(tensordict, self.episode_key)
        if len(slices) == 1:
            return label_episode(tensordict, **self.keys, **self.label_kwargs)
        parts = []
        for sl in slices:
            part = tensordict[sl].clone(recurse=False)
            name = f"episode {tensordict.get(self.episode_key)[sl.start].flatten()[0].item()}"
            parts.append(label_episode(part, episode_name=name, **self.keys, **self.label_kwargs))
        return torch.cat(parts, 0)


NOISE_READINGS = ("official", "paper")


class ActionNoise(Transform):
    """Minor/major action noise of eq. 431, for the critic only, at sample time.

    Writes two critic-only entries and leaves everything else as it is:
    ``noised_action`` (A_t plus the noise) and ``noise_level`` (B, 1): 0
    clean, 1 minor, 2 major. :class:`~torchrl_hdp.objectives.HDPCriticLoss`
    scores ``noised_action`` and regresses major-noise samples to 0 (eqs.
    432–433), while the Guider and the Actor read the clean ``action``: the
    transform is safe on the replay buffer. Minor noise is
    ``clip(σ₁ z, tau_n1, tau_n2)``, major ``σ₂ z``, z ~ N(0, I); the clip
    bounds may be per action dimension (tensors broadcast over the last dim).
    Two readings of eq. 431 (``reading``):

    * ``"official"`` (default; the authors' code): 50 % clean, 25 % minor,
      25 % major, and σ = μ (μ read as a standard deviation);
    * ``"paper"``: P ∈ {0, 1} with equal probability — every sample is minor
      or major, none clean — and N(0, μI) with μ a variance, σ = √μ.

    ``p_clean`` / ``p_minor`` override the reading's shares. The official
    choice of bounds is ± half a finger radius, in the units of the action it
    sees (normalised if a normaliser ran before it). Seeded through its own
    ``torch.Generator``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = ActionNoise(tau_n1=-0.05, tau_n2=0.05, seed=0)
        >>> td = TensorDict(action=torch.zeros(8, 16, 2), batch_size=[8])
        >>> out = t(td)
        >>> sorted(out["noise_level"].unique().tolist()) <= [0, 1, 2]
        True
        >>> bool((out["action"] == 0).all())  # the clean action is untouched
        True
    """

    def __init__(
        self,
        *,
        tau_n1: float | torch.Tensor,
        tau_n2: float | torch.Tensor,
        mu1: float = 0.1,
        mu2: float = 1.0,
        reading: str = "official",
        p_clean: float | None = None,
        p_minor: float | None = None,
        action_key: NestedKey = "action",
        noised_action_key: NestedKey = "noised_action",
        noise_level_key: NestedKey = "noise_level",
        seed: int | None = None,
    ) -> None:
        super().__init__(in_keys=[action_key], out_keys=[noised_action_key, noise_level_key])
        if reading not in NOISE_READINGS:
            raise ValueError(f"reading must be one of {NOISE_READINGS}, got {reading!r}")
        default = (0.5, 0.25) if reading == "official" else (0.0, 0.5)
        p_clean = default[0] if p_clean is None else p_clean
        p_minor = default[1] if p_minor is None else p_minor
        if not (0 <= p_clean and 0 <= p_minor and p_clean + p_minor <= 1):
            raise ValueError(
                f"need p_clean, p_minor >= 0 and p_clean + p_minor <= 1, got {p_clean}, {p_minor}"
            )
        tau_n1 = torch.as_tensor(tau_n1, dtype=torch.float32)
        tau_n2 = torch.as_tensor(tau_n2, dtype=torch.float32)
        if (tau_n1 > tau_n2).any():
            raise ValueError(f"tau_n1 ({tau_n1}) must be <= tau_n2 ({tau_n2})")
        self.tau_n1, self.tau_n2, self.mu1, self.mu2 = tau_n1, tau_n2, mu1, mu2
        self.reading = reading
        # eq. 431's N(0, μI): μ a std (official) or a variance (paper)
        self.sigma1, self.sigma2 = (mu1, mu2) if reading == "official" else (mu1**0.5, mu2**0.5)
        self.p_clean, self.p_minor = p_clean, p_minor
        self.action_key, self.noised_action_key = action_key, noised_action_key
        self.noise_level_key = noise_level_key
        self.generator = torch.Generator()
        self.generator.manual_seed(int(seed) if seed is not None else torch.seed())
        #: ``(rank, world)``: each sample is rank ``rank``'s share of a global batch ``world``
        #: times larger, and the noise its rows of that batch's draw (the Trainer sets it
        #: under DDP); ``None``: the sample is the whole batch
        self.shard: tuple[int, int] | None = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        b = tensordict.batch_size[0]
        g = self.generator
        # drawn on the generator's device (CPU), then moved: the same stream on any device
        # under DDP, this rank's rows of the global batch's draw (see ``shard``)
        u = batch_rand((b,), generator=g, device=g.device, shard=self.shard)
        level = (u >= self.p_clean).long() + (u >= self.p_clean + self.p_minor).long()
        z = batch_randn(action.shape, generator=g, dtype=action.dtype, device=g.device,
                        shard=self.shard)
        shape = (b,) + (1,) * (action.ndim - 1)
        lv = level.view(shape).to(action.device)
        z = z.to(action.device)
        lo = self.tau_n1.to(device=action.device, dtype=action.dtype)
        hi = self.tau_n2.to(device=action.device, dtype=action.dtype)
        minor = torch.clamp(self.sigma1 * z, lo, hi)  # eq. 431, P = 1
        major = self.sigma2 * z  # eq. 431, P = 0
        noise = torch.where(lv == 1, minor, torch.where(lv == 2, major, torch.zeros_like(z)))
        tensordict.set(self.noised_action_key, action + noise)
        tensordict.set(self.noise_level_key, level.to(action.device).unsqueeze(-1))
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


class ObjectPointCloud(Transform):
    """Sample-time transform: the object point cloud of every observation frame.

    The dataset stores the cloud once, in the object frame (``object_points.npy``); frame ``t``'s
    world cloud is ``R(q_t) p + x_t`` with ``object_pose = [x, q (xyzw)]``, the same rigid motion
    :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` applies (point ``i`` is the same material
    point in every frame, as the modified PointNet's per-point stacking assumes). Writes
    ``point_cloud`` (B, T_o, N, 3) from ``object_pose`` (B, T_o, 7), and the ``next`` one.
    ``points`` of shape (E, N, 3) are one cloud per episode (Tilt's box changes size): sample
    ``b`` takes cloud ``episode[b]`` (the replay buffer's ``episode`` entry, shared by its
    ``next`` window).

    Example:
        >>> from tensordict import TensorDict
        >>> t = ObjectPointCloud(torch.tensor([[1.0, 0.0, 0.0]]))
        >>> pose = torch.tensor([0.0, 0.0, 0.5, 0.0, 0.0, 0.7071068, 0.7071068]).expand(1, 2, 7)
        >>> cloud = t(TensorDict(object_pose=pose, batch_size=[1]))["point_cloud"]
        >>> cloud.shape, [round(v, 4) + 0.0 for v in cloud[0, 0, 0].tolist()]
        (torch.Size([1, 2, 1, 3]), [0.0, 1.0, 0.5])
    """

    def __init__(self, points: torch.Tensor, pose_key: str = "object_pose",
                 out_key: str = "point_cloud", episode_key: str = "episode") -> None:
        super().__init__(in_keys=[pose_key], out_keys=[out_key])
        points = torch.as_tensor(points, dtype=torch.float32)
        if points.ndim not in (2, 3) or points.shape[-1] != 3:
            raise ValueError(f"points must be (N, 3) or (episodes, N, 3), got "
                             f"{tuple(points.shape)}")
        self.register_buffer("points", points)
        self.pose_key, self.out_key, self.episode_key = pose_key, out_key, episode_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        for prefix in ((), ("next",)):
            key = (*prefix, self.pose_key)
            if key not in tensordict.keys(include_nested=True):
                continue
            pose = tensordict.get(key)
            quat = pose[..., 3:7]  # normalised first, as envs.rotation.quat_to_matrix does
            rot = unit_quat_to_matrix(quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True))
            if self.points.ndim == 2:
                cloud = torch.einsum("...ij,nj->...ni", rot, self.points)
            else:  # (B,) episode ids -> (B, 1, N, 3) clouds, broadcast over the T_o frames
                episode = tensordict.get(self.episode_key)
                pts = self.points[episode].reshape(*episode.shape, *[1] * (rot.ndim - 2 -
                                                   episode.ndim), *self.points.shape[1:])
                cloud = torch.einsum("...ij,...nj->...ni", rot, pts)
            tensordict.set((*prefix, self.out_key), cloud + pose[..., None, :3])
        return tensordict

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict
