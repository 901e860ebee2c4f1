"""Native on-disk episode format: one memmapped TensorDict per episode, written atomically.

Layout::

    root/
      meta.json                      task, thresholds, keys (free-form JSON dict)
      episodes/episode_000000/       TensorDict.memmap of one episode, batch (N,)
      episodes/episode_000001/
      episodes/.tmp-episode_000002-<uuid>/   an interrupted write: skipped on load

Each episode is written to a temporary directory and renamed into place
(``os.rename`` is atomic on one filesystem), so a crash never leaves a
half-written ``episode_*`` directory; ``meta.json`` is replaced the same way.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = [
    "write_episode",
    "write_meta",
    "load_meta",
    "load_dataset",
    "validate_episode",
    "pad_episode",
]

_TMP = ".tmp-"


def _as_td(td: TensorDictBase | Mapping[str, Any], name: str) -> TensorDictBase:
    if isinstance(td, TensorDictBase):
        if td.batch_dims != 1:
            raise ValueError(f"{name}: expected batch (N,), got {tuple(td.shape)}")
        return td
    lengths = {}
    for key, value in td.items():
        lengths[key] = len(value)
    if len(set(lengths.values())) > 1:
        raise ValueError(f"{name}: mismatched lengths between keys: {lengths}")
    if not lengths:
        raise ValueError(f"{name}: no entries")
    n = next(iter(lengths.values()))
    return TensorDict({k: torch.as_tensor(v) for k, v in td.items()}, batch_size=[n])


def validate_episode(td: TensorDictBase, name: str = "episode") -> None:
    """Raise ``ValueError`` naming ``name`` and the key for NaN/inf or an empty episode.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> validate_episode(TensorDict(action=torch.zeros(3, 2), batch_size=[3]))
    """
    if td.shape[0] < 1:
        raise ValueError(f"{name}: empty episode")
    for key, value in td.items(include_nested=True, leaves_only=True):
        if isinstance(value, torch.Tensor) and value.is_floating_point():
            if not torch.isfinite(value).all():
                bad = int((~torch.isfinite(value)).reshape(value.shape[0], -1).any(1).nonzero()[0])
                raise ValueError(f"{name}: key {key!r} contains NaN or inf (first at step {bad})")


def pad_episode(td: TensorDictBase, length: int) -> TensorDictBase:
    """Pad an episode to ``length`` steps by repeating its last frame.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> pad_episode(TensorDict(a=torch.arange(2), batch_size=[2]), 4)["a"].tolist()
        [0, 1, 1, 1]
    """
    n = td.shape[0]
    if n >= length:
        return td
    idx = torch.clamp(torch.arange(length), max=n - 1)
    return td[idx]


def _atomic_json(path: Path, obj: dict) -> None:
    tmp = path.with_name(f"{_TMP}{path.name}-{uuid.uuid4().hex}")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_meta(root: str | os.PathLike, meta: Mapping[str, Any]) -> None:
    """Atomically write ``root/meta.json`` (task, thresholds, keys...).

    Example:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> write_meta(d, {"task": "pusht"}); load_meta(d)["task"]
        'pusht'
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    _atomic_json(root / "meta.json", dict(meta))


def load_meta(root: str | os.PathLike) -> dict:
    """Read ``root/meta.json`` (``{}`` if absent)."""
    path = Path(root) / "meta.json"
    if not path.exists():
        return {}
    with open(path) as fh:
        return json.load(fh)


def write_episode(
    root: str | os.PathLike,
    index: int,
    td: TensorDictBase | Mapping[str, Any],
    meta: Mapping[str, Any] | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Write one episode (batch ``(N,)``) as a memmapped TensorDict, atomically.

    The td (or a dict of equal-length arrays) is validated first (NaN/inf,
    mismatched lengths: ``ValueError`` naming the episode and key), memmapped
    into ``root/episodes/.tmp-...`` and renamed to ``episode_{index:06d}``.
    ``meta``, if given, atomically replaces ``root/meta.json``.

    Example:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> root = tempfile.mkdtemp()
        >>> _ = write_episode(root, 0, TensorDict(action=torch.zeros(4, 2), batch_size=[4]),
        ...                   meta={"task": "demo"})
        >>> [ep.shape for ep in load_dataset(root)]
        [torch.Size([4])]
    """
    name = f"episode {index}"
    td = _as_td(td, name)
    validate_episode(td, name)
    episodes = Path(root) / "episodes"
    episodes.mkdir(parents=True, exist_ok=True)
    final = episodes / f"episode_{int(index):06d}"
    if final.exists() and not overwrite:
        raise FileExistsError(f"{name}: {final} exists (pass overwrite=True)")
    tmp = episodes / f"{_TMP}{final.name}-{uuid.uuid4().hex}"
    try:
        td.detach().cpu().memmap(prefix=str(tmp), copy_existing=True)
        if final.exists():
            trash = episodes / f"{_TMP}old-{final.name}-{uuid.uuid4().hex}"
            os.rename(final, trash)
            os.rename(tmp, final)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if meta is not None:
        write_meta(root, meta)
    return final


def load_dataset(
    root: str | os.PathLike,
    *,
    min_length: int = 1,
    on_short: str = "pad",
    required_keys: tuple = (),
) -> list[TensorDict]:
    """Load every complete episode under ``root/episodes`` in index order.

    Incomplete temporary directories (interrupted writes) are skipped with a
    warning. Each episode is validated (NaN/inf -> ``ValueError`` naming the
    episode and key; a missing ``required_keys`` entry -> ``KeyError``).
    Episodes shorter than ``min_length`` (e.g. the horizon) are padded by
    repeating the last frame with a warning (``on_short="pad"``) or rejected
    (``on_short="reject"``).

    Example:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> root = tempfile.mkdtemp()
        >>> _ = write_episode(root, 0, TensorDict(action=torch.zeros(2, 1), batch_size=[2]))
        >>> load_dataset(root, min_length=3)[0].shape  # doctest: +SKIP
        torch.Size([3])
    """
    if on_short not in ("pad", "reject"):
        raise ValueError(f"on_short must be 'pad' or 'reject', got {on_short!r}")
    episodes = Path(root) / "episodes"
    if not episodes.is_dir():
        raise FileNotFoundError(f"no episodes directory under {root}")
    out = []
    for path in sorted(episodes.iterdir()):
        if path.name.startswith(_TMP):
            warnings.warn(f"skipping incomplete episode write {path.name}", stacklevel=2)
            continue
        if not path.name.startswith("episode_"):
            continue
        name = f"episode {int(path.name.split('_')[1])}"
        try:
            td = TensorDict.load_memmap(str(path))
        except Exception as err:
            raise ValueError(f"{name}: cannot be read from {path}: {err}") from err
        validate_episode(td, name)
        for key in required_keys:
            if key not in td.keys(include_nested=True):
                raise KeyError(f"{name}: missing key {key!r}")
        if td.shape[0] < min_length:
            if on_short == "reject":
                raise ValueError(
                    f"{name}: {td.shape[0]} steps, shorter than min_length={min_length}"
                )
            warnings.warn(
                f"{name}: {td.shape[0]} steps < min_length={min_length}; padded by repeating "
                "the last frame",
                stacklevel=2,
            )
            td = pad_episode(td, min_length)
        out.append(td)
    return out
