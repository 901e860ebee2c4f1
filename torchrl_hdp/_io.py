"""File-system guarantees shared by the whole package: atomic writes, directory locks,
stale temp-file clean-up and worker processes that end with their parent.

This is the lowest layer (it imports nothing of the package), so ``data``, ``eval``, ``viz``
and the trainer all write through the same :func:`atomic_path`.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import socket
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout

__all__ = [
    "DirectoryLock",
    "DirectoryBusy",
    "TMP_DIR_PREFIX",
    "atomic_dir",
    "atomic_path",
    "die_with_parent",
    "remove_stale_tmp",
]

#: the name prefix of the temporary folders :func:`atomic_dir` writes (and swaps out)
TMP_DIR_PREFIX = ".tmp-"


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is fsynced and renamed onto ``path``.

    A reader never sees a half-written file, a failure leaves no temp file behind, and the
    file gets the usual mode (``0o666 & ~umask``, not ``mkstemp``'s 0600). Temporary names are
    ``.<name>.<random><suffix>.tmp`` (see :func:`remove_stale_tmp`).

    Example:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
        >>> with atomic_path(out) as tmp:
        ...     _ = tmp.write_text("hi")
        >>> out.read_text()
        'hi'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix + ".tmp")
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:  # the bytes are on disk before the rename
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder path next to ``path``; on success it is renamed onto ``path``.

    The folder version of :func:`atomic_path`: the caller creates and fills the yielded path
    (``.tmp-<name>-<random>``, not yet created). On success an existing ``path`` is first
    renamed aside (``.tmp-old-<name>-<random>``), the new folder takes its name, and the old one
    is deleted, so a reader sees the old folder or the new one, never a mix; a failure deletes
    the temporary folder and leaves ``path`` as it was. Both temporary names start with
    :data:`TMP_DIR_PREFIX`, so a reader can skip (and a cleaner remove) what a killed writer left.

    Example:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "episode"
        >>> for text in ("old", "new"):
        ...     with atomic_dir(out) as tmp:
        ...         tmp.mkdir()
        ...         _ = (tmp / "a.txt").write_text(text)
        >>> (out / "a.txt").read_text(), sorted(p.name for p in out.parent.iterdir())
        ('new', ['episode'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f"{TMP_DIR_PREFIX}{path.name}-{uuid.uuid4().hex}"
    try:
        yield tmp
        if path.exists():
            trash = path.parent / f"{TMP_DIR_PREFIX}old-{path.name}-{uuid.uuid4().hex}"
            os.rename(path, trash)
            os.rename(tmp, path)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    """The process umask, read without changing it (``os.umask`` would, racing other threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:  # no /proc (not Linux): the usual default
        return 0o022
    return 0o022


def remove_stale_tmp(folder: str | os.PathLike) -> list[Path]:
    """Delete the hidden ``.*.tmp`` files :func:`atomic_path` leaves when a process is killed.

    ``folder`` and every folder below it are searched.

    Call it only while holding the folder's :class:`DirectoryLock` (no live writer can own
    them then). Returns the removed paths.

    Example:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp()); _ = (d / ".last.pt.x1.tmp").write_text("")
        >>> [p.name for p in remove_stale_tmp(d)]
        ['.last.pt.x1.tmp']
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for p in sorted(folder.rglob(".*.tmp")):
        if p.is_file():
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def _torchrun_job() -> str | None:
    """The id of the ``torchrun`` job of several processes this one belongs to, or None."""
    run_id = os.environ.get("TORCHELASTIC_RUN_ID")
    try:
        world = int(os.environ.get("WORLD_SIZE", "1"))
    except ValueError:
        world = 1
    return run_id if run_id and world > 1 else None


class DirectoryBusy(RuntimeError):
    """Another live process holds the :class:`DirectoryLock` of a folder."""


class DirectoryLock:
    """An exclusive ``filelock`` on ``folder/.lock`` that names its holder.

    The holder (pid, host, command line, start time) is written to ``folder/.lock.owner`` so a
    refused process can say who is using the folder. The ranks of one ``torchrun`` job share
    it: a rank refused (``wait=False``) because another rank of its job holds it goes on.
    The OS releases the lock when the holder dies (SIGKILL included), so a stale ``.lock``
    file never blocks a rerun.

    Args:
        folder: the directory to lock (created if missing).
        what: how the folder is named in messages (``"output directory"``, ``"dataset"``).

    Example:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> with DirectoryLock(d, "output directory"):
        ...     pass
    """

    def __init__(self, folder: str | os.PathLike, what: str = "directory") -> None:
        self.folder = Path(folder)
        self.what = what
        self._lock: FileLock | None = None

    @property
    def owner_file(self) -> Path:
        return self.folder / ".lock.owner"

    def holder(self) -> str:
        """Who holds the lock, as written by it (``"an unknown process"`` if unreadable)."""
        try:
            o = json.loads(self.owner_file.read_text())
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(o["since"]))
            return f"pid {o['pid']} on {o['host']} ({o['cmd']}), since {since}"
        except (OSError, ValueError, KeyError, TypeError):
            return "an unknown process"

    def acquire(self, wait: bool = False, on_wait: str | None = None) -> DirectoryLock:
        """Take the lock; ``wait=False`` raises :class:`DirectoryBusy` naming the holder."""
        self.folder.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.folder / ".lock"), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            if not wait and self._join_own_job():
                return self
            if not wait:
                raise DirectoryBusy(
                    f"the {self.what} {self.folder} is in use by {self.holder()}; wait for it "
                    f"to finish or use another {self.what}"
                ) from None
            print(
                f"waiting for {self.holder()}, which holds the {self.what} {self.folder}"
                + (f" ({on_wait})" if on_wait else ""),
                file=sys.stderr,
                flush=True,
            )
            lock = FileLock(str(self.folder / ".lock"), timeout=-1)
            lock.acquire()
        self._lock = lock
        owner = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "cmd": " ".join(sys.argv) or sys.executable,
            "since": time.time(),
            "job": _torchrun_job(),
        }
        with atomic_path(self.owner_file) as tmp:
            tmp.write_text(json.dumps(owner))
        return self

    def _join_own_job(self, patience_s: float = 30.0) -> bool:
        """True when the holder is another rank of this ``torchrun`` job (the ranks of one job
        share its folder: rank 0 alone writes there); the holder's record is awaited a while,
        as the rank that took the lock may not have written it yet."""
        job = _torchrun_job()
        if job is None:
            return False
        deadline = time.monotonic() + patience_s
        while True:
            try:
                holder_job = json.loads(self.owner_file.read_text()).get("job")
            except (OSError, ValueError, AttributeError):
                holder_job = None
            if holder_job is not None or time.monotonic() > deadline:
                return holder_job == job
            time.sleep(0.05)

    def release(self) -> None:
        if self._lock is not None:
            self.owner_file.unlink(missing_ok=True)
            self._lock.release()
            self._lock = None

    def __enter__(self) -> DirectoryLock:
        return self.acquire() if self._lock is None else self

    def __exit__(self, *exc: object) -> None:
        self.release()


def die_with_parent() -> None:
    """Make this (worker) process receive SIGTERM when its parent dies (Linux ``prctl``).

    A ``multiprocessing`` pool initializer: demo-generation workers of a killed parent stop at
    once instead of finishing (and writing) their episodes. A no-op off Linux.
    """
    if not sys.platform.startswith("linux"):
        return
    PR_SET_PDEATHSIG = 1
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before prctl ran
        os.kill(os.getpid(), signal.SIGTERM)
