"""Faults of issue 24 a user hits through the recipes: real runs, real processes, real files.

3. resuming with a changed dataset is refused, naming the change;
4. a refused resume changes nothing in the run folder (``config.yaml`` included);
5. bad config values are refused by type and range before any work, naming the expected form;
7. two runs of one command (training, or writing one dataset) never race;
8. a complete, read-only dataset is used without a single write;
10. demo-generation workers end with their killed parent;
11. ``~`` in paths is the home folder; ``eval.json`` / ``last.pt`` get the usual 0644 mode.

The 0644 check rests on the umask of the test process (022 usually).
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pymunk")
ROOT = Path(__file__).resolve().parents[1]
RECIPES = ROOT / "recipes"
# a short smoke run: two demos, 8 steps, one test seed
FAST = [
    "preset=smoke",
    "train.pretrain_steps=4",
    "train.actor_steps=4",
    "train.ckpt_every=4",
    "train.eval_every=0",
    "eval.n_seeds=1",
    "eval.num_envs=1",
    "eval.n_rendered=1",
]


def _env(home: Path | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    if home is not None:
        env["HOME"] = str(home)
    return env


def run(
    *args: str, cwd: Path, home: Path | None = None, script: str = "pusht.py", check: bool = True
) -> subprocess.CompletedProcess:
    out = subprocess.run(
        [sys.executable, str(RECIPES / script), *args],
        cwd=cwd,
        env=_env(home),
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check and out.returncode != 0:
        raise AssertionError(out.stdout[-2000:] + out.stderr[-4000:])
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished short run: ``<tmp>/run`` trained on ``<tmp>/data``; returns ``<tmp>``."""
    tmp = tmp_path_factory.mktemp("trained")
    run(*FAST, f"data.root={tmp}/data", f"train.out_dir={tmp}/run", cwd=tmp)
    return tmp


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder``: ``{relative path: (inode, mtime_ns)}``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[p.relative_to(folder).as_posix()] = (st.st_ino, st.st_mtime_ns)
    return out


# ---------------------------------------------------------------- 11. paths and modes
def test_outputs_get_the_usual_mode(trained):
    umask = os.umask(0)
    os.umask(umask)
    for name in ("last.pt", "eval.json", "config.yaml", "rollouts.png"):
        mode = stat.S_IMODE((trained / "run" / name).stat().st_mode)
        assert mode == 0o666 & ~umask, (name, oct(mode))


def test_home_in_paths_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    from torchrl_hdp.recipe import compose

    cfg = compose("pusht", "hdp", "smoke", ["train.out_dir=~/run", "data.root=~/data"])
    assert cfg.train.out_dir == str(tmp_path / "run") and cfg.data.root == str(tmp_path / "data")


# ---------------------------------------------------------------- 4. refused resume
def test_refused_resume_changes_nothing_in_the_run_folder(trained):
    before = _files(trained / "run")
    config = (trained / "run" / "config.yaml").read_text()
    out = run(
        *FAST,
        f"data.root={trained}/data",
        f"train.out_dir={trained}/run",
        "model.down_dims=[8,16]",
        cwd=trained,
        check=False,
    )
    assert out.returncode != 0
    assert "another configuration (1 keys differ: model.down_dims" in out.stderr
    assert (trained / "run" / "config.yaml").read_text() == config  # the prompt app reads it
    assert _files(trained / "run") == before


# ---------------------------------------------------------------- 3. changed dataset
def test_resume_with_a_changed_dataset_is_refused(trained, tmp_path):
    import shutil

    shutil.copytree(trained / "run", tmp_path / "run")
    shutil.copytree(trained / "data", tmp_path / "data")
    out = run(
        *FAST,
        f"data.root={tmp_path}/data",
        f"train.out_dir={tmp_path}/run",
        "data.n_demos=3",
        cwd=tmp_path,
        check=False,
    )
    assert out.returncode != 0, out.stdout[-1000:]
    assert "resumed from" not in out.stdout
    assert "trained on another dataset: the dataset has 3 episodes" in out.stderr


# ---------------------------------------------------------------- 5. config validation
BAD = {
    "train.batch_size=abc": "train.batch_size='abc': expected an integer > 0",
    "train.batch_size=0": "train.batch_size=0: expected an integer > 0",
    "train.batch_size=-4": "train.batch_size=-4: expected an integer > 0",
    "train.lr_actor=abc": "train.lr_actor='abc': expected a number > 0",
    "train.log_every=0": "train.log_every=0: expected an integer > 0",
    "train.ckpt_every=0": "train.ckpt_every=0: expected an integer > 0",
    "train.actor_steps=-5": "train.actor_steps=-5: expected an integer > 0",
    "train.pretrain_steps=-1": "train.pretrain_steps=-1: expected an integer >= 0",
    "eval.n_seeds=0": "eval.n_seeds=0: expected an integer > 0",
    "train.out_dir=": "train.out_dir=None: expected a string (non-empty)",
    "model.down_dims=8,16": "model.down_dims='8,16': expected a list of integers > 0, like",
    "model.use_guider=maybe": "model.use_guider='maybe': expected true or false",
    "loss.eta=-1": "loss.eta=-1: expected a number >= 0",
    "loss.denoising=both": "loss.denoising='both': expected one of ['oneshot', 'iterative']",
    "task.T_a=20": "task.T_a=20: the executed actions must fit in the predicted chunk",
}


@pytest.mark.parametrize("override", sorted(BAD))
def test_bad_config_value_names_the_key_and_the_expected_form(override):
    from torchrl_hdp.recipe import compose

    with pytest.raises(SystemExit) as info:
        compose("pusht", "hdp", "smoke", [override])
    assert BAD[override] in str(info.value)


def test_bad_config_is_refused_before_any_work(tmp_path):
    out = run(
        "preset=smoke",
        "train.log_every=0",
        "task.T_a=20",
        f"data.root={tmp_path}/data",
        f"train.out_dir={tmp_path}/run",
        cwd=tmp_path,
        check=False,
    )
    assert out.returncode != 0
    assert "invalid configuration (2 keys)" in out.stderr
    assert not (tmp_path / "data").exists() and not (tmp_path / "run").exists()


def test_valid_zero_eval_every_means_off():
    from torchrl_hdp.recipe import compose

    assert compose("pusht", "hdp", "smoke", ["train.eval_every=0"]).train.eval_every == 0


# ---------------------------------------------------------------- 7. locks
def _wait_for(predicate, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError("condition not reached")
        time.sleep(0.05)


@pytest.mark.slow
def test_two_runs_of_one_command_do_not_race(tmp_path):
    args = [*FAST, f"data.root={tmp_path}/data", f"train.out_dir={tmp_path}/run"]
    first = subprocess.Popen(
        [sys.executable, str(RECIPES / "pusht.py"), *args],
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(lambda: (tmp_path / "run").exists() or first.poll() is not None)
        second = run(*args, cwd=tmp_path, check=False)
    finally:
        out, err = first.communicate(timeout=600)
    assert first.returncode == 0, err[-3000:]
    assert second.returncode != 0
    assert f"is in use by pid {first.pid}" in second.stderr
    assert "pusht.py" in second.stderr  # the holder's command line


def test_a_busy_output_directory_is_refused_naming_the_holder(tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from torchrl_hdp._io import DirectoryLock; "
            "lock = DirectoryLock(sys.argv[1], 'output directory').acquire(); "
            "print('held', flush=True); time.sleep(120)",
            str(tmp_path / "run"),
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        out = run(
            "preset=smoke",
            f"data.root={tmp_path}/data",
            f"train.out_dir={tmp_path}/run",
            cwd=tmp_path,
            check=False,
        )
    finally:
        holder.kill()
        holder.wait()
    assert out.returncode != 0
    assert f"{tmp_path / 'run'} is in use by pid {holder.pid}" in out.stderr
    assert not (tmp_path / "data").exists()  # refused before any work


def test_two_generations_of_one_dataset_do_not_both_write(tmp_path):
    root = tmp_path / "d"
    cmd = [
        sys.executable,
        str(RECIPES / "pusht_dataset.py"),
        "--root",
        str(root),
        "--n",
        "8",
        "--workers",
        "1",
    ]
    # started together: one writes, the other waits for its lock, then finds every episode
    procs = [
        subprocess.Popen(
            cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    writers = [i for i, (_, err) in enumerate(outs) if "Push-T demos ->" in err]
    assert len(writers) == 1, outs  # the episodes were generated once, by one process
    other = 1 - writers[0]
    if "waiting for" in outs[other][1]:  # they overlapped: the message names the holder
        assert f"waiting for pid {procs[writers[0]].pid}" in outs[other][1]
    assert sorted(p.name for p in (root / "episodes").iterdir()) == [
        f"episode_{i:06d}" for i in range(8)
    ]


# ---------------------------------------------------------------- 8. read-only dataset
def test_complete_read_only_dataset_is_used_without_writing(tmp_path):
    from torchrl_hdp.experts.collect import pusht_demos as generate

    root = tmp_path / "d"
    generate(root, 2, workers=1, max_steps=20, progress=False)
    before = _files(root)
    modes = {p: p.stat().st_mode for p in [root, *root.rglob("*")]}
    for p in modes:
        p.chmod(stat.S_IMODE(modes[p]) & ~0o222)
    try:
        eps = generate(root, 2, workers=1, max_steps=20, progress=False)
    finally:
        for p, mode in modes.items():
            p.chmod(stat.S_IMODE(mode))
    assert len(eps) == 2
    assert _files(root) == before  # not one file written, replaced or added


# ---------------------------------------------------------------- 10. orphaned workers
def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in status


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_generation_workers_end_with_their_killed_parent(tmp_path):
    root = tmp_path / "d"
    parent = subprocess.Popen(
        [
            sys.executable,
            str(RECIPES / "pusht_dataset.py"),
            "--root",
            str(root),
            "--n",
            "60",
            "--workers",
            "2",
        ],
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for(
            lambda: (
                len(list((root / "episodes").glob("episode_*"))) >= 1
                if (root / "episodes").exists()
                else parent.poll() is not None
            )
        )
        workers = [c for c in _children(parent.pid) if _alive(c)]
        assert workers, "the pool's workers were not found"
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    written = sorted((root / "episodes").glob("episode_*"))
    time.sleep(5)  # an orphaned worker would finish its episode (about a second) and write it
    alive = [w for w in workers if _alive(w)]
    for w in alive:  # leave nothing behind, whatever the outcome
        os.kill(w, signal.SIGKILL)
    assert alive == [], "workers outlived their parent"
    assert sorted((root / "episodes").glob("episode_*")) == written, "written after the kill"


# ---------------------------------------------------------------- 9. the robomimic importer
def test_robomimic_import_names_a_missing_file_and_a_non_hdf5_one(tmp_path):
    pytest.importorskip("h5py")
    out = run(str(tmp_path / "nope.hdf5"), "--out", str(tmp_path / "out"), cwd=tmp_path,
              script="robomimic_import.py", check=False)
    assert out.returncode != 0 and "nope.hdf5: no such file" in out.stderr
    fake = tmp_path / "notes.hdf5"
    fake.write_text("not an HDF5 file")
    out = run(str(fake), "--out", str(tmp_path / "out"), cwd=tmp_path,
              script="robomimic_import.py", check=False)
    assert out.returncode != 0 and "notes.hdf5: not an HDF5 file" in out.stderr
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- 4. the prompt app's config
def test_prompt_app_refuses_a_config_that_does_not_describe_the_checkpoint(trained, tmp_path):
    import shutil

    from torchrl_hdp.recipe import load_policy

    shutil.copytree(trained / "run", tmp_path / "run")
    policy, _ = load_policy(tmp_path / "run")  # the run's own config.yaml: fine
    config = tmp_path / "run" / "config.yaml"
    config.write_text(config.read_text().replace("- 16\n  - 32\n", "- 8\n  - 16\n", 1))
    with pytest.raises(SystemExit, match=r"another configuration \(1 keys differ: model.down"):
        load_policy(tmp_path / "run")
