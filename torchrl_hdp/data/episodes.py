"""Native on-disk episode format: one memmapped TensorDict per episode, written atomically.

Layout::

    root/
      meta.json                      task, thresholds, keys (free-form JSON dict)
      episodes/episode_000000/       TensorDict.memmap of one episode, batch (N,), and
                                     checksum.json: blake2b of each *.memmap file at creation
      episodes/episode_000001/
      episodes/.tmp-episode_000002-<uuid>/   an interrupted write: skipped on load

Each episode is written to a temporary directory and renamed into place
(:func:`torchrl_hdp._io.atomic_dir`; ``os.rename`` is atomic on one filesystem), so a crash
never leaves a half-written ``episode_*`` directory; ``meta.json`` is replaced file-wise
(:func:`~torchrl_hdp._io.atomic_path`).

Integrity: on load, each ``*.memmap`` file's size is checked against the shape and dtype in
its TensorDict ``meta.json`` *before* it is mapped (tensordict would otherwise grow a cut file
back with zeros), and its bytes against ``checksum.json``. A damaged episode is an error that
names the episode, the file and how to regenerate it. Loading a 100-episode Push-T dataset,
hashes included, takes about 0.3 s on a shared 2-core CPU, so the check runs on every load.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from .._io import TMP_DIR_PREFIX, atomic_dir, atomic_path

__all__ = [
    "write_episode",
    "write_meta",
    "load_meta",
    "load_dataset",
    "remove_incomplete_writes",
    "dataset_identity",
    "describe_dataset_change",
    "verify_episode",
    "validate_episode",
    "pad_episode",
]

_TMP = TMP_DIR_PREFIX  # atomic_dir's temporary folders: readers skip them, cleaners remove them
CHECKSUM_FILE = "checksum.json"
_EPISODE_DIR = re.compile(r"episode_(\d+)")
_CHUNK = 1 << 20


def _file_digest(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _memmap_files(folder: Path) -> dict[str, tuple[Path, int | None]]:
    """``{relative key path: (file, expected bytes)}`` from tensordict's ``meta.json`` files.

    ``expected`` is ``None`` where the layout gives no size (nested tensors).
    """
    out: dict[str, tuple[Path, int | None]] = {}
    for meta_path in sorted(folder.rglob("meta.json")):
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{meta_path}: unreadable tensordict layout ({err})") from err
        for key, entry in meta.items():
            if not isinstance(entry, dict) or "dtype" not in entry or "shape" not in entry:
                continue
            file = meta_path.parent / f"{key}.memmap"
            size = None
            if not entry.get("is_nested", False):
                dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."))
                n = 1
                for d in entry["shape"]:
                    n *= int(d)
                size = n * torch.empty((), dtype=dtype).element_size()
            out[file.relative_to(folder).as_posix()] = (file, size)
    return out


def _write_checksums(folder: Path) -> None:
    files = {rel: _file_digest(f) for rel, (f, _) in _memmap_files(folder).items()}
    body = {"algorithm": "blake2b-128", "files": files}
    (folder / CHECKSUM_FILE).write_text(json.dumps(body, indent=1, sort_keys=True))


def verify_episode(
    folder: str | os.PathLike, name: str = "episode", *, checksum: bool = True
) -> None:
    """Check an episode folder's files before it is loaded; ``ValueError`` names what is wrong.

    Every ``*.memmap`` file must exist and have the size its shape and dtype give (tensordict
    would grow a cut file back with zeros); with ``checksum`` its bytes must match the
    ``checksum.json`` written at creation (an episode written before checksums existed has
    none and is only size-checked).

    Example:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> path = write_episode(tempfile.mkdtemp(), 0, TensorDict(a=torch.ones(3), batch_size=[3]))
        >>> verify_episode(path)
    """
    folder = Path(folder)
    remedy = (
        f"the episode is damaged: restore {folder} from a copy, or delete that folder and "
        f"rerun the command that wrote the dataset (it writes only missing episodes)"
    )
    if not (folder / "meta.json").exists():
        raise ValueError(f"{name}: {folder} has no meta.json (not a memmapped episode); {remedy}")
    files = _memmap_files(folder)
    for file, size in files.values():
        if not file.exists():
            raise ValueError(f"{name}: {file} is missing; {remedy}")
        actual = file.stat().st_size
        if size is not None and actual != size:
            raise ValueError(
                f"{name}: {file} has {actual} bytes, its shape and dtype in "
                f"{file.parent / 'meta.json'} need {size}; {remedy}"
            )
    sums_path = folder / CHECKSUM_FILE
    if not checksum or not sums_path.exists():
        return
    try:
        sums = json.loads(sums_path.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{name}: {sums_path} is unreadable ({err}); {remedy}") from err
    for rel, want in sums.items():
        if rel not in files:
            raise ValueError(f"{name}: {sums_path} lists {rel}, which the episode lacks; {remedy}")
        got = _file_digest(files[rel][0])
        if got != want:
            raise ValueError(
                f"{name}: {files[rel][0]} does not match its checksum in "
                f"{sums_path} (blake2b {got} != {want}); {remedy}"
            )


def dataset_identity(episodes: list[TensorDictBase]) -> dict[str, Any]:
    """What identifies a dataset in a checkpoint: episode count, lengths and content digests.

    A content digest is a blake2b over every entry's bytes (keys sorted), so it is the same
    for an episode in RAM and on disk. :func:`describe_dataset_change` names the difference
    between two identities.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ident = dataset_identity([TensorDict(a=torch.zeros(3), batch_size=[3])])
        >>> ident["episodes"], ident["lengths"]
        (1, [3])
    """
    lengths, digests = [], []
    for ep in episodes:
        h = hashlib.blake2b(digest_size=8)
        for key in sorted(ep.keys(include_nested=True, leaves_only=True), key=str):
            value = ep.get(key)
            if not isinstance(value, torch.Tensor):
                continue
            h.update(str(key).encode())
            h.update(str(value.dtype).encode() + str(tuple(value.shape)).encode())
            h.update(value.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes())
        lengths.append(int(ep.shape[0]))
        digests.append(h.hexdigest())
    return {
        "episodes": len(lengths),
        "steps": sum(lengths),
        "lengths": lengths,
        "checksums": digests,
    }


def describe_dataset_change(
    saved: Mapping[str, Any] | None, current: Mapping[str, Any] | None
) -> str | None:
    """``None`` when two :func:`dataset_identity` values agree, else a sentence naming the change.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> a = dataset_identity([TensorDict(x=torch.zeros(3), batch_size=[3])])
        >>> b = dataset_identity([TensorDict(x=torch.zeros(4), batch_size=[4])])
        >>> describe_dataset_change(a, b)
        'episode 0 has 4 steps, it had 3'
    """
    if saved == current:
        return None
    if saved is None or current is None:
        return (
            "the checkpoint has no dataset identity (written before datasets were part of "
            "the signature)"
            if saved is None
            else "this run has no dataset identity"
        )
    if saved["episodes"] != current["episodes"]:
        return (
            f"the dataset has {current['episodes']} episodes ({current['steps']} steps), "
            f"it had {saved['episodes']} ({saved['steps']} steps)"
        )
    for e, (a, b) in enumerate(zip(saved["lengths"], current["lengths"])):
        if a != b:
            return f"episode {e} has {b} steps, it had {a}"
    for e, (a, b) in enumerate(zip(saved["checksums"], current["checksums"])):
        if a != b:
            return f"episode {e}'s content differs (digest {b}, it was {a})"
    return "the dataset identity differs"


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
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True))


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
    try:
        with open(path) as fh:
            meta = json.load(fh)
    except ValueError as err:
        raise ValueError(
            f"{path} is not valid JSON ({err}); restore it or delete the dataset "
            f"folder {path.parent} to write it again"
        ) from err
    if not isinstance(meta, dict):
        raise ValueError(f"{path} holds a {type(meta).__name__}, expected a JSON object")
    return meta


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
    with atomic_dir(final) as tmp:
        td.detach().cpu().memmap(prefix=str(tmp), copy_existing=True)
        _write_checksums(tmp)
    if meta is not None:
        write_meta(root, meta)
    return final


def remove_incomplete_writes(root: str | os.PathLike) -> list[Path]:
    """Delete the temporary folders and files interrupted writes left under ``root``.

    Call it only while holding the dataset's lock (no live writer can own them then).

    Example:
        >>> import tempfile, pathlib
        >>> root = pathlib.Path(tempfile.mkdtemp())
        >>> (root / "episodes" / ".tmp-x").mkdir(parents=True)
        >>> [p.name for p in remove_incomplete_writes(root)]
        ['.tmp-x']
    """
    root = Path(root)
    removed = []
    for folder in (root, root / "episodes"):
        if not folder.is_dir():
            continue
        for p in sorted(folder.iterdir()):
            if p.name.startswith(_TMP) or (p.name.startswith(".") and p.name.endswith(".tmp")):
                if p.is_dir():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                removed.append(p)
    return removed


def load_dataset(
    root: str | os.PathLike,
    *,
    min_length: int = 1,
    on_short: str = "pad",
    required_keys: tuple = (),
    verify: bool = True,
) -> list[TensorDict]:
    """Load every complete episode under ``root/episodes`` in index order.

    Incomplete temporary directories (interrupted writes) are skipped with a
    warning. Each episode is validated (NaN/inf -> ``ValueError`` naming the
    episode and key; a missing ``required_keys`` entry -> ``KeyError``).
    Episodes shorter than ``min_length`` (e.g. the horizon) are padded by
    repeating the last frame with a warning (``on_short="pad"``) or rejected
    (``on_short="reject"``).

    Before an episode is mapped, its files are checked (:func:`verify_episode`: sizes from
    its layout, and with ``verify`` the checksums written at creation), and anything in
    ``episodes/`` that is not an ``episode_NNNNNN`` folder is an error naming it.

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
    seen: dict[int, str] = {}
    for path in sorted(episodes.iterdir()):
        if path.name.startswith(_TMP):
            warnings.warn(f"skipping incomplete episode write {path.name}", stacklevel=2)
            continue
        if path.name.startswith("."):  # hidden files: the lock, editors' leftovers
            continue
        match = _EPISODE_DIR.fullmatch(path.name)
        if match is None or not path.is_dir():
            raise ValueError(
                f"{path}: unexpected entry in {episodes}; it holds only episode folders named "
                f"episode_NNNNNN (e.g. episode_000001). Move it out of the dataset"
            )
        name = f"episode {int(match.group(1))}"
        if int(match.group(1)) in seen:
            raise ValueError(
                f"{path}: a second folder for {name} ({seen[int(match.group(1))]}); "
                "keep one of them"
            )
        seen[int(match.group(1))] = path.name
        verify_episode(path, name, checksum=verify)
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
