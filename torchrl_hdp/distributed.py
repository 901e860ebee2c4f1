"""Training and evaluating on several processes: PyTorch's DDP through ``torchrun``.

``torchrun --nproc_per_node N script.py ...`` starts N copies of a script and gives each
``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``. This module
reads them (:func:`torchrun_env`), starts the process group (:func:`init_from_env`: NCCL
on GPUs, gloo on CPUs, with a timeout so that a dead rank ends the job) and holds what the
:class:`~torchrl_hdp.train.Trainer` and :func:`~torchrl_hdp.eval.evaluate` need to make N
processes compute what one process computes:

* **one global batch.** ``train.batch_size`` is the global batch B. Every rank draws the
  same B sample indices (the sampler's generator is seeded alike everywhere) and keeps its
  own B / N rows (:class:`ShardedSampler`); every random draw of a loss over the batch (the
  diffusion timestep k, the noise ε, the critic's action noise) is drawn for all B rows and
  sliced the same way (:func:`batch_randn_like`, :func:`batch_randint`, inside
  :func:`global_batch`), and a batch statistic that is not a plain mean of per-sample
  terms is reduced over all ranks (:func:`batch_mean`). So N ranks x B/N rows, with
  DDP averaging the gradients, take the step one process takes with B rows, and every
  random stream stays identical on every rank (a checkpoint of any rank resumes on any
  number of ranks).
* **one writer.** :func:`is_main` is False on every rank but 0; checkpoints, logs, plots,
  rerun files and JSON results are written by rank 0 only.

Outside ``torchrun`` (or with ``WORLD_SIZE=1``) nothing here changes anything.

This is the package's ground floor: it imports nothing of ``torchrl_hdp``.
"""

from __future__ import annotations

import contextlib
import datetime
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import Tensor, nn

__all__ = [
    "DistContext",
    "DistributedFailure",
    "ShardedSampler",
    "all_gather_objects",
    "barrier",
    "batch_mean",
    "batch_rand",
    "batch_randint",
    "batch_randn",
    "batch_randn_like",
    "broadcast_object",
    "current_shard",
    "failure_message",
    "global_batch",
    "init_from_env",
    "is_main",
    "rank",
    "sync_tensors",
    "torchrun_env",
    "world_size",
    "wrap_ddp",
]

#: seconds a collective may wait for a silent peer before the job is ended (``HDP_DIST_TIMEOUT``)
DEFAULT_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in a ``torchrun`` job: ``rank`` of ``world_size``.

    Example:
        >>> DistContext(rank=1, world_size=2, local_rank=1).shard
        (1, 2)
    """

    rank: int
    world_size: int
    local_rank: int

    @property
    def shard(self) -> tuple[int, int]:
        return self.rank, self.world_size

    @property
    def is_main(self) -> bool:
        return self.rank == 0


class DistributedFailure(RuntimeError):
    """A collective failed: another rank died, was killed or stopped answering."""


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    if value is None or value == "":
        return None
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r}: expected an integer "
                         f"(torchrun sets it)") from None


def torchrun_env() -> DistContext | None:
    """This process's place in a ``torchrun`` job from its environment; ``None`` outside one.

    A job of one process (``WORLD_SIZE=1``) is ``None`` too: it runs as a plain process.

    Example:
        >>> import os
        >>> torchrun_env() if "WORLD_SIZE" not in os.environ else None
    """
    world = _env_int("WORLD_SIZE")
    if world is None or world <= 1:
        return None
    rank_, local = _env_int("RANK"), _env_int("LOCAL_RANK")
    if rank_ is None or not 0 <= rank_ < world:
        raise ValueError(f"WORLD_SIZE={world} but RANK={os.environ.get('RANK')!r}: expected "
                         f"an integer in [0, {world}) (start the script with torchrun)")
    return DistContext(rank_, world, rank_ if local is None else local)


def _timeout_s() -> float:
    raw = os.environ.get("HDP_DIST_TIMEOUT", "")
    if raw == "":
        return DEFAULT_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ValueError(f"HDP_DIST_TIMEOUT={raw!r}: expected a number of seconds > 0")
    return value


def init_from_env(device: torch.device | str = "cpu") -> DistContext | None:
    """Start (or join) the default process group of a ``torchrun`` job; ``None`` outside one.

    The backend is NCCL when ``device`` is a GPU and gloo otherwise; the timeout of every
    collective is ``HDP_DIST_TIMEOUT`` seconds (default 300), after which a rank that waits
    for a dead peer fails instead of hanging. A GPU device also becomes this process's
    current device.

    Example:
        >>> init_from_env("cpu") if "WORLD_SIZE" not in os.environ else None
    """
    ctx = torchrun_env()
    if ctx is None:
        return None
    device = torch.device(device)
    if not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend, timeout=datetime.timedelta(seconds=_timeout_s()),
                                device_id=device if device.type == "cuda" else None)
    elif dist.get_world_size() != ctx.world_size or dist.get_rank() != ctx.rank:
        raise RuntimeError(
            f"a process group of rank {dist.get_rank()}/{dist.get_world_size()} is running, "
            f"but the environment says RANK={ctx.rank}, WORLD_SIZE={ctx.world_size}")
    return ctx


def world_size() -> int:
    """Processes in the running group (1 when there is none)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def rank() -> int:
    """This process's rank in the running group (0 when there is none)."""
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def is_main() -> bool:
    """True on the process that writes files: rank 0, or the only process.

    Example:
        >>> is_main()
        True
    """
    return rank() == 0


def barrier() -> None:
    """Wait for every rank (nothing to wait for without a process group)."""
    if world_size() > 1:
        dist.barrier()


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """Rank ``src``'s ``obj`` on every rank (picklable objects; ``obj`` itself alone)."""
    if world_size() == 1:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


def all_gather_objects(obj: Any) -> list[Any]:
    """Every rank's ``obj``, in rank order, on every rank (``[obj]`` alone)."""
    if world_size() == 1:
        return [obj]
    out: list[Any] = [None] * world_size()
    dist.all_gather_object(out, obj)
    return out


# --------------------------------------------------------------------- the global batch
_SHARD: tuple[int, int] | None = None


@contextlib.contextmanager
def global_batch(shard: tuple[int, int] | None) -> Iterator[None]:
    """Within it, batch draws and :func:`batch_mean` treat a batch as rank ``r``'s rows of
    ``world`` equal shares of one global batch (``shard = (r, world)``; ``None``: as is).

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> full = torch.randn(4, 2, generator=g)
        >>> _ = g.manual_seed(0)
        >>> with global_batch((1, 2)):
        ...     mine = batch_randn((2, 2), generator=g)
        >>> torch.equal(mine, full[2:])
        True
    """
    global _SHARD
    previous, _SHARD = _SHARD, (None if shard is None or shard[1] == 1 else tuple(shard))
    try:
        yield
    finally:
        _SHARD = previous


def current_shard() -> tuple[int, int] | None:
    """The ``(rank, world)`` of the enclosing :func:`global_batch`, or ``None``."""
    return _SHARD


def _draw(fn: Callable[..., Tensor], shape: Sequence[int], shard: tuple[int, int] | None,
          **kwargs: Any) -> Tensor:
    shape = tuple(shape)
    shard = _SHARD if shard is None else (None if shard[1] == 1 else shard)
    if shard is None or not shape:
        return fn(shape, **kwargs)
    r, world = shard
    n = shape[0]
    # the whole batch's draw, so every rank's stream advances alike and the rows match
    full = fn((n * world, *shape[1:]), **kwargs)
    return full[r * n:(r + 1) * n]


def batch_randn(shape: Sequence[int], *, shard: tuple[int, int] | None = None,
                **kwargs: Any) -> Tensor:
    """``torch.randn(shape)``, dim 0 being this rank's share of the global batch.

    ``shard`` overrides the enclosing :func:`global_batch`; ``kwargs`` go to ``torch.randn``.

    Example:
        >>> batch_randn((3, 2), generator=torch.Generator().manual_seed(0)).shape
        torch.Size([3, 2])
    """
    return _draw(torch.randn, shape, shard, **kwargs)


def batch_rand(shape: Sequence[int], *, shard: tuple[int, int] | None = None,
               **kwargs: Any) -> Tensor:
    """``torch.rand(shape)`` over the global batch (see :func:`batch_randn`).

    Example:
        >>> batch_rand((2,), shard=(0, 1)).shape
        torch.Size([2])
    """
    return _draw(torch.rand, shape, shard, **kwargs)


def batch_randn_like(x: Tensor) -> Tensor:
    """``torch.randn_like(x)`` over the global batch (dim 0 of ``x`` is this rank's rows).

    Example:
        >>> batch_randn_like(torch.zeros(2, 3)).shape
        torch.Size([2, 3])
    """
    return _draw(torch.randn, x.shape, None, dtype=x.dtype, device=x.device)


def batch_randint(high: int, shape: Sequence[int], **kwargs: Any) -> Tensor:
    """``torch.randint(high, shape)`` over the global batch (see :func:`batch_randn`).

    Example:
        >>> int(batch_randint(5, (7,)).max()) < 5
        True
    """
    return _draw(lambda s, **kw: torch.randint(0, high, s, **kw), shape, None, **kwargs)


def batch_mean(x: Tensor) -> Tensor:
    """The mean of ``x`` over the global batch (``x.mean()`` outside :func:`global_batch`).

    Every rank holds an equal share, so the global mean is the mean of the ranks' means.
    No gradient flows through the other ranks' shares: use it on detached statistics.

    Example:
        >>> batch_mean(torch.tensor([1.0, 3.0]))
        tensor(2.)
    """
    mean = x.mean()
    if _SHARD is None or world_size() == 1:
        return mean
    total = mean.detach().clone()
    dist.all_reduce(total)
    return total / _SHARD[1]


class ShardedSampler:
    """A TorchRL sampler that keeps rank ``r``'s rows of each global batch drawn by ``sampler``.

    ``sample(storage, B)`` asks ``sampler`` for the ``B`` indices of the global batch (the
    same on every rank: its generator is seeded alike) and returns rows
    ``r * B / world .. (r + 1) * B / world``; only those are read from the storage and
    transformed. Everything else (``state_dict``, ``extend``, ...) is ``sampler``'s.

    Example:
        >>> from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
        >>> class Fixed(SamplerWithoutReplacement):
        ...     def sample(self, storage, batch_size):
        ...         return torch.arange(batch_size) * 10, {}
        >>> ShardedSampler(Fixed(), rank=1, world_size=2).sample(None, 4)[0]
        tensor([20, 30])
    """

    def __init__(self, sampler: Any, rank: int, world_size: int) -> None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank must lie in [0, {world_size}), got {rank}")
        self.__dict__["inner"] = sampler
        self.__dict__["shard"] = (int(rank), int(world_size))

    def sample(self, storage: Any, batch_size: int) -> tuple[Any, dict]:
        r, world = self.shard
        if batch_size % world:
            raise ValueError(f"the global batch ({batch_size}) must split evenly across "
                             f"{world} ranks: choose a multiple of {world}")
        index, info = self.inner.sample(storage, batch_size)
        n = batch_size // world
        rows = slice(r * n, (r + 1) * n)
        if isinstance(index, tuple):  # one index tensor per storage dim
            index = tuple(i[rows] for i in index)
        else:
            index = index[rows]
        info = {k: (v[rows] if isinstance(v, Tensor) and v.shape[:1] == (batch_size,) else v)
                for k, v in info.items()}
        return index, info

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.inner, name, value)


# --------------------------------------------------------------------- DDP
class _TrainedStep(nn.Module):
    """``loss(batch, parts=parts)`` as a module whose parameters are only the trained ones.

    DDP hooks the parameters of the module it wraps and syncs gradients when its
    ``forward`` runs; the loss calls its networks through functional parameter swaps, not
    their ``forward``, so DDP wraps this step instead. The Parameter objects are the
    networks' own (no copy); frozen networks and targets stay outside, local to each rank.
    """

    def __init__(self, loss: nn.Module, parts: tuple[str, ...], params: list[nn.Parameter]):
        super().__init__()
        self.trained = nn.ParameterList(params)
        object.__setattr__(self, "_loss", loss)  # not a submodule: DDP must not see it
        self.parts = parts

    def forward(self, batch: Any) -> dict[Any, Tensor]:
        out = self._loss(batch, parts=self.parts)
        # a plain dict: DDP looks for the output tensors in dicts, lists and tuples only
        return {k: out.get(k) for k in out.keys(True, True)}


def wrap_ddp(loss: nn.Module, parts: tuple[str, ...], params: list[nn.Parameter],
             device: torch.device) -> nn.Module:
    """A ``DistributedDataParallel`` step: ``ddp(batch)`` is ``loss(batch, parts=parts)`` as a
    dict, and the backward of its losses averages the gradients of ``params`` over ranks.

    Every parameter in ``params`` must get a gradient at every step (those of the networks
    the phase trains). Parameters are broadcast from rank 0 when it is built; the module
    has no buffers (targets and EMA copies are not in it).
    """
    from torch.nn.parallel import DistributedDataParallel

    step = _TrainedStep(loss, parts, params)
    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(step, device_ids=ids)  # no buffers: nothing else to sync


def sync_tensors(tensors: Sequence[Tensor], src: int = 0) -> None:
    """Overwrite ``tensors`` (in place) with rank ``src``'s values, on every rank."""
    if world_size() == 1:
        return
    seen: set[int] = set()
    for t in tensors:
        if id(t) in seen:
            continue
        seen.add(id(t))
        dist.broadcast(t.data, src=src)


def failure_message(err: BaseException, step: int) -> str:
    """What a rank says when a collective fails: which rank, at which step, what to do."""
    ctx = torchrun_env()
    who = f"rank {ctx.rank} of {ctx.world_size}" if ctx else "this process"
    return (f"{who} lost contact with the other ranks at step {step} ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}): a rank died, was killed or "
            f"timed out (HDP_DIST_TIMEOUT={_timeout_s():g} s). The job stops; running the same "
            f"command again resumes from the last checkpoint")
