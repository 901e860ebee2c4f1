"""torchrl_hdp._io.atomic_dir: the folder write that episodes and the zarr exporter share."""

from __future__ import annotations

import pytest

from torchrl_hdp._io import TMP_DIR_PREFIX, atomic_dir


def _write(path, text, fail=False):
    with atomic_dir(path) as tmp:
        assert tmp.name.startswith(TMP_DIR_PREFIX) and not tmp.exists()
        tmp.mkdir()
        (tmp / "a.txt").write_text(text)
        if fail:
            raise RuntimeError("killed mid-write")


def test_a_failed_write_leaves_the_old_folder_and_no_temporary(tmp_path):
    out = tmp_path / "ep"
    _write(out, "old")
    with pytest.raises(RuntimeError, match="killed"):
        _write(out, "new", fail=True)
    assert (out / "a.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["ep"]


def test_a_first_write_that_fails_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        _write(tmp_path / "sub" / "ep", "x", fail=True)
    assert list((tmp_path / "sub").iterdir()) == []


def test_overwrite_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "ep"
    _write(out, "old")
    (out / "stale.txt").write_text("from the old version")
    _write(out, "new")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    assert (out / "a.txt").read_text() == "new"
