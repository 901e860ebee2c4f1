"""HDP macro-transition tuples from a TorchRL replay buffer.

Horizons (Diffusion Policy's, written down once). For an anchor step ``t`` of
an episode (the current observation):

* ``observation``      frames ``t - T_o + 1 .. t``                (B, T_o, ...)
* ``action``           frames ``t - T_o + 1 .. t - T_o + T_p``    (B, T_p, A)
* ``next/observation`` the same window ``T_r`` steps later        (B, T_o, ...)
* ``next/action``      the same window ``T_r`` steps later        (B, T_p, A)
* ``objective_contact``, ``next/objective_contact``, ``next/reward``,
  ``next/reached`` (and every other stored entry) at the anchor ``t``.

Every frame index is clamped to its own episode: windows never cross an
episode boundary and the edges repeat the first/last frame (Diffusion
Policy's padding), the same continuation the contact labels assume. Anchors
are drawn uniformly over all steps of all episodes.

The sampler and TorchRL's ``SliceSampler``. :class:`HDPWindowSampler` *is* a
``SliceSampler`` (slices of W = T_r + max(T_o, T_p) frames): it finds the
episodes the way TorchRL does (``traj_key``, default ``"episode"``, or given
``episode_lengths``) but draws its own slices, for three reasons:

* TorchRL's slices start inside the episode and stop at its end
  (``strict_length``), or are padded with zeros (``pad_output``) or spanned;
  none repeats the edge frames, so the first T_o - 1 and last steps of an
  episode are never anchors with full windows. Ours draws anchors uniformly
  over all steps and clamps each frame to the episode.
* TorchRL returns a flat ``(B * W,)`` index and per-frame info, and
  ``TensorDictReplayBuffer.sample`` writes that info into the sample *after*
  the buffer's transforms run. :class:`HDPWindows` turns ``(B * W,)`` frames
  into ``(B,)`` tuples, so a plain ``SliceSampler`` + ``HDPWindows`` as a
  buffer transform fails ("Failed to set the metadata ... shape mismatch");
  it works only outside the buffer (``HDPWindows(...)(rb.sample().reshape(-1, W))``).
  Ours returns a ``(B, W)`` index, so the info (``index``, ``(B, W)``) fits
  the ``(B,)`` tuples and ``HDPWindows`` runs as a buffer transform.
* ``batch_size`` counts tuples (B), not frames (B * W) as ``SliceSampler``'s
  does: the buffer's samples are macro-transitions.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    TensorDictReplayBuffer,
)
from torchrl.data.replay_buffers.samplers import SliceSampler
from torchrl.envs.transforms import Transform

from ..distributed import torchrun_env

__all__ = ["HDPWindowSampler", "HDPWindows", "make_replay_buffer", "rank_scratch_dir"]


class HDPWindowSampler(SliceSampler):
    """A ``SliceSampler`` of HDP windows: uniform anchors, ``(B, W)`` clamped frame indices.

    Args:
        episode_lengths: length of each episode, in storage order (episode ``e``
            occupies ``[sum(len[:e]), sum(len[:e+1]))``); ``None``: find the
            episodes in the storage through ``traj_key``, as ``SliceSampler`` does.

    Keyword Args:
        T_o, T_p, T_r: observation, prediction and Q-learning horizons.
        traj_key: the storage's episode-id entry (used when ``episode_lengths`` is None).
        seed: seed of the sampler's ``torch.Generator``.

    ``sample(storage, B)`` returns the ``(B, W)`` frame indices of B anchors
    drawn uniformly over all stored steps (see the module docstring for why
    this is not ``SliceSampler.sample``).

    Example:
        >>> s = HDPWindowSampler([3, 4], T_o=2, T_p=3, T_r=1, seed=0)
        >>> idx, _ = s.sample(None, 5)
        >>> idx.shape
        torch.Size([5, 4])
        >>> s.windows(torch.tensor([0, 3])).tolist()  # edges repeat the first frame
        [[0, 0, 1, 2], [3, 3, 4, 5]]
    """

    def __init__(
        self, episode_lengths: Sequence[int] | None = None, *, T_o: int, T_p: int, T_r: int,
        traj_key: NestedKey = "episode", seed: int | None = None,
    ) -> None:
        for name, v in (("T_o", T_o), ("T_p", T_p), ("T_r", T_r)):
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        width = int(T_r) + max(int(T_o), int(T_p))
        super().__init__(slice_len=width, traj_key=traj_key, strict_length=False)
        self._fixed = episode_lengths is not None
        self.ends = self.starts = None
        if self._fixed:
            lengths = torch.as_tensor(list(episode_lengths), dtype=torch.long)
            if lengths.numel() == 0 or (lengths < 1).any():
                raise ValueError(f"need at least one episode, all of length >= 1, got {lengths}")
            self.ends = torch.cumsum(lengths, 0)
            self.starts = self.ends - lengths
        self.T_o, self.T_p, self.T_r = int(T_o), int(T_p), int(T_r)
        self.width = width
        self.offsets = torch.arange(self.width) - (self.T_o - 1)
        self.generator = torch.Generator()
        self.generator.manual_seed(int(seed) if seed is not None else torch.seed())

    @property
    def n_steps(self) -> int:
        return int(self.ends[-1])

    def windows(self, anchors: torch.Tensor) -> torch.Tensor:
        """Clamped frame indices ``(B, W)`` of the given global anchor steps."""
        ep = torch.searchsorted(self.ends, anchors, right=True)
        lo, hi = self.starts[ep, None], self.ends[ep, None] - 1
        return torch.minimum(torch.maximum(anchors[:, None] + self.offsets, lo), hi)

    def _episodes_from_storage(self, storage) -> None:
        # SliceSampler's own episode discovery; episodes are contiguous in storage order
        start, stop, lengths = self._get_stop_and_length(storage)
        start = start[:, 0]
        if (stop[:, 0] - start + 1 != lengths).any():
            raise RuntimeError("HDPWindowSampler needs each episode stored contiguously "
                               "(an episode wraps around the storage's end)")
        order = torch.argsort(start)
        self.starts, self.ends = start[order].long(), (start + lengths)[order].long()
        if (self.starts[1:] != self.ends[:-1]).any() or self.starts[0] != 0:
            raise RuntimeError("HDPWindowSampler needs the episodes to tile the storage")

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if self.ends is None:
            if storage is None:
                raise RuntimeError("HDPWindowSampler without episode_lengths needs a storage")
            self._episodes_from_storage(storage)
        if storage is not None and len(storage) < self.n_steps:
            raise RuntimeError(
                f"storage holds {len(storage)} steps, the sampler expects {self.n_steps}"
            )
        anchors = torch.randint(self.n_steps, (batch_size,), generator=self.generator)
        return self.windows(anchors), {}

    def extend(self, index: torch.Tensor) -> None:
        super().extend(index)
        if not self._fixed:
            self.ends = self.starts = None  # found again in the storage at the next sample

    def add(self, index: torch.Tensor) -> None:
        super().add(index)
        if not self._fixed:
            self.ends = self.starts = None

    def _empty(self) -> None:
        """Nothing to clear: the sampler keeps no per-sample state besides its generator."""

    def dumps(self, path) -> None:
        torch.save(self.state_dict(), f"{path}/hdp_window_sampler.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(f"{path}/hdp_window_sampler.pt"))

    def state_dict(self) -> dict[str, Any]:
        return {"ends": self.ends, "generator": self.generator.get_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore the generator; the episode boundaries must be this sampler's own.

        The boundaries come from the data this sampler was built on; restoring other ones
        would sample windows across episodes or never reach new ones, so they are an error.
        A sampler that finds its episodes in the storage and has not looked yet adopts the
        saved ones (found again after the next write).
        """
        saved = state_dict["ends"]
        saved = None if saved is None else torch.as_tensor(saved)
        if self.ends is None:
            self.ends = saved
            self.starts = None if saved is None else torch.cat([saved.new_zeros(1), saved[:-1]])
        elif saved is None or not torch.equal(saved, self.ends):
            other = "no episodes" if saved is None else (
                f"{saved.numel()} episodes, {int(saved[-1])} steps (lengths "
                f"{torch.diff(saved, prepend=saved.new_zeros(1)).tolist()[:8]}...)")
            raise ValueError(
                f"the saved sampler is of another dataset: {other}, this one has "
                f"{self.ends.numel()} episodes, {self.n_steps} steps"
            )
        self.generator.set_state(state_dict["generator"])


class HDPWindows(Transform):
    """Slice sampled ``(B, W)`` frame windows into HDP tuples of batch ``(B,)``.

    Runs at sample time (``forward``); ``inv`` is the identity. See the module
    docstring for the index arithmetic. A flat ``(B * W,)`` batch (TorchRL's
    ``SliceSampler`` with ``slice_len=W``, W = T_r + max(T_o, T_p)) is read as
    B slices of W frames (outside the buffer: see the module docstring).

    Keyword Args:
        T_o, T_p, T_r: horizons.
        observation_keys: windowed over ``T_o`` (missing ones are skipped).
        action_keys: windowed over ``T_p``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> w = TensorDict(observation=torch.arange(10.).view(2, 5, 1),
        ...                action=torch.arange(10.).view(2, 5, 1), batch_size=[2, 5])
        >>> out = HDPWindows(T_o=2, T_p=3, T_r=2)(w)
        >>> out["next", "observation"][0, :, 0].tolist()
        [2.0, 3.0]
    """

    def __init__(
        self,
        *,
        T_o: int,
        T_p: int,
        T_r: int,
        observation_keys: Sequence[NestedKey] = ("observation", "point_cloud"),
        action_keys: Sequence[NestedKey] = ("action",),
    ) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.T_o, self.T_p, self.T_r = int(T_o), int(T_p), int(T_r)
        self.observation_keys = list(observation_keys)
        self.action_keys = list(action_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        T_o, T_p, T_r = self.T_o, self.T_p, self.T_r
        width = T_r + max(T_o, T_p)
        if tensordict.batch_dims == 1 and tensordict.shape[0] % width == 0:
            # a SliceSampler's flat (B * W,) slices of W consecutive frames
            tensordict = tensordict.reshape(-1, width)
        if tensordict.batch_dims != 2 or tensordict.shape[1] < width:
            raise ValueError(f"HDPWindows expects a (B, W >= {width}) window batch or "
                             f"(B * {width},) slices, got {tensordict.shape}")
        out = tensordict[:, T_o - 1].clone(recurse=False)  # anchor entries
        keys = tensordict.keys(include_nested=True, leaves_only=True)
        for key, horizon in [(k, T_o) for k in self.observation_keys] + [
            (k, T_p) for k in self.action_keys
        ]:
            if key not in keys:
                continue
            value = tensordict.get(key)
            out.set(key, value[:, :horizon])
            nkey = ("next", key) if isinstance(key, str) else ("next", *key)
            out.set(nkey, value[:, T_r : T_r + horizon])
        return out

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


def _check_dtypes(ep: TensorDictBase, e: int, keys: Sequence[NestedKey]) -> None:
    """Observations and actions are floating point: an integer one names the episode and key."""
    present = ep.keys(include_nested=True, leaves_only=True)
    for key in keys:
        if key in present and not ep.get(key).is_floating_point():
            raise TypeError(
                f"episode {e}: {key!r} is {ep.get(key).dtype}; observations and actions must be "
                f"floating point (convert them with .float() when importing the data)"
            )


def rank_scratch_dir(scratch_dir: str | os.PathLike) -> str:
    """The folder this process's memmap storage uses for ``scratch_dir``.

    ``scratch_dir`` itself in a plain process; under ``torchrun`` this rank's own copy,
    ``<scratch_dir>-rank<RANK>`` (what :func:`make_replay_buffer` writes there).

    Example:
        >>> import os
        >>> rank_scratch_dir("out/buffer") if "WORLD_SIZE" not in os.environ else "out/buffer"
        'out/buffer'
    """
    job = torchrun_env()
    return str(scratch_dir) if job is None else f"{str(scratch_dir).rstrip('/')}-rank{job.rank}"


def make_replay_buffer(
    episodes: Sequence[TensorDictBase],
    *,
    T_o: int,
    T_p: int,
    T_r: int,
    batch_size: int,
    storage: str = "memmap",
    scratch_dir: str | None = None,
    prefetch: int | None = None,
    transforms: Sequence[Transform] = (),
    seed: int | None = None,
    observation_keys: Sequence[NestedKey] = ("observation", "point_cloud"),
    action_keys: Sequence[NestedKey] = ("action",),
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` that samples HDP macro-transition tuples.

    Each episode td (batch ``(N,)``, holding ``observation``, ``action``, and
    either the contact labels or what :class:`~torchrl_hdp.data.PhasedContacts`
    needs to compute them) is written with ``extend``, one episode at a time,
    so write-time transforms (``inv``) see whole episodes. ``episode`` and
    ``step`` entries (int64) are added. Sampled batches follow DESIGN.md's
    contract; see the module docstring for the windows.

    Args:
        episodes: the episodes, each a TensorDict with batch ``(N,)``.

    Keyword Args:
        T_o, T_p, T_r: horizons. batch_size: samples per ``rb.sample()``.
        storage: ``"memmap"`` (``LazyMemmapStorage`` under ``scratch_dir``, a
            temporary directory by default) or ``"tensor"`` (in RAM). Under ``torchrun``
            each rank writes its own copy, in ``<scratch_dir>-rank<RANK>`` (emptied first):
            the ranks never write one another's files.
        prefetch: batches prefetched by background threads.
        transforms: appended in order; their ``inv`` runs on write (e.g.
            ``PhasedContacts``), their ``forward`` on sample after the tuple is
            built (e.g. ``Normaliser``, ``ActionNoise``).
        seed: seed of the anchor sampler.
        observation_keys, action_keys: entries windowed over T_o / T_p.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ep = TensorDict(observation=torch.randn(20, 5), action=torch.randn(20, 2),
        ...                 objective_contact=torch.zeros(20, 3), batch_size=[20])
        >>> rb = make_replay_buffer([ep, ep[:7]], T_o=2, T_p=16, T_r=8, batch_size=4,
        ...                         storage="tensor", seed=0)
        >>> batch = rb.sample()
        >>> batch["action"].shape, batch["next", "observation"].shape
        (torch.Size([4, 16, 2]), torch.Size([4, 2, 5]))
    """
    episodes = list(episodes)
    if not episodes:
        raise ValueError("make_replay_buffer needs at least one episode")
    lengths = []
    for e, ep in enumerate(episodes):
        if not isinstance(ep, TensorDictBase) or ep.batch_dims != 1:
            raise ValueError(f"episode {e}: expected a TensorDict with batch (N,), got {type(ep)} "
                             f"{getattr(ep, 'shape', None)}")
        lengths.append(ep.shape[0])
        _check_dtypes(ep, e, [*observation_keys, *action_keys])
    total = sum(lengths)
    if storage == "memmap":
        if scratch_dir is None:
            scratch_dir = tempfile.mkdtemp(prefix="hdp_rb_")
        elif torchrun_env() is not None:
            scratch_dir = rank_scratch_dir(scratch_dir)
            shutil.rmtree(scratch_dir, ignore_errors=True)  # this rank's copy of an earlier run
        store = LazyMemmapStorage(total, scratch_dir=scratch_dir)
    elif storage == "tensor":
        store = LazyTensorStorage(total)
    else:
        raise ValueError(f"storage must be 'memmap' or 'tensor', got {storage!r}")
    sampler = HDPWindowSampler(lengths, T_o=T_o, T_p=T_p, T_r=T_r, seed=seed)
    rb = TensorDictReplayBuffer(
        storage=store, sampler=sampler, batch_size=batch_size, prefetch=prefetch
    )
    rb.append_transform(
        HDPWindows(T_o=T_o, T_p=T_p, T_r=T_r, observation_keys=observation_keys,
                   action_keys=action_keys)
    )
    for t in transforms:
        rb.append_transform(t)
    for e, ep in enumerate(episodes):
        ep = ep.clone(recurse=False)
        n = ep.shape[0]
        ep.set("episode", torch.full((n,), e, dtype=torch.long))
        ep.set("step", torch.arange(n, dtype=torch.long))
        rb.extend(ep)
    if len(rb) != total:
        raise RuntimeError(f"wrote {len(rb)} steps, expected {total}")
    return rb

