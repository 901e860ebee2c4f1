"""DDP through torchrun on CPU (gloo, 2 processes): one process's step, checkpoints, kills.

The 2-rank runs start the way users start them, ``torchrun --standalone --nproc_per_node 2``
on tests/ddp_worker.py; the 1-process runs are the same functions in this process. The
expectation is always the single process with the whole global batch.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from torchrl_hdp import distributed
from torchrl_hdp._io import DirectoryBusy, DirectoryLock
from torchrl_hdp.distributed import ShardedSampler, batch_mean, batch_randn, global_batch

pytest.importorskip("pymunk")
HERE = Path(__file__).resolve().parent
import ddp_worker  # noqa: E402  (tests/ is on the path: pytest's rootdir-relative import)

TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
            "2"]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")}
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=str(HERE.parent), HDP_DIST_TIMEOUT="60")
    return env


def torchrun(*args: str, timeout: float = 240, **popen) -> subprocess.CompletedProcess:
    return subprocess.run([*TORCHRUN, str(HERE / "ddp_worker.py"), *args], env=_env(),
                          capture_output=True, text=True, timeout=timeout, **popen)


# ----------------------------------------------------------------- one process, no group
def test_global_batch_draws_are_the_rows_of_the_whole_batch():
    g = torch.Generator().manual_seed(7)
    whole = torch.randn(6, 3, generator=g)
    parts = []
    for r in range(3):
        g.manual_seed(7)
        with global_batch((r, 3)):
            parts.append(batch_randn((2, 3), generator=g))
    assert torch.equal(torch.cat(parts), whole)
    with global_batch(None):  # outside DDP: a plain draw
        plain = torch.randn(2, 3, generator=torch.Generator().manual_seed(7))
        assert batch_randn((2, 3), generator=g.manual_seed(7)).equal(plain)
    assert batch_mean(torch.tensor([1.0, 2.0, 6.0])).item() == 3.0


def test_sharded_sampler_splits_one_draw():
    class Fixed:
        def sample(self, storage, batch_size):
            return torch.arange(batch_size).repeat_interleave(2).reshape(batch_size, 2), {}

    rows = [ShardedSampler(Fixed(), r, 2).sample(None, 4)[0] for r in (0, 1)]
    assert rows[0].tolist() == [[0, 0], [1, 1]] and rows[1].tolist() == [[2, 2], [3, 3]]
    with pytest.raises(ValueError, match="multiple of 2"):
        ShardedSampler(Fixed(), 0, 2).sample(None, 3)


def test_outside_torchrun_nothing_changes(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert distributed.torchrun_env() is None and distributed.init_from_env() is None
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "5")
    with pytest.raises(ValueError, match="RANK='5'"):
        distributed.torchrun_env()


def test_ranks_of_one_job_share_the_folder_lock(tmp_path, monkeypatch):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from torchrl_hdp._io import DirectoryLock; "
         "lock = DirectoryLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)",
         str(tmp_path)], env={**_env(), "TORCHELASTIC_RUN_ID": "job-a", "WORLD_SIZE": "2"},
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setenv("WORLD_SIZE", "2")
        monkeypatch.setenv("TORCHELASTIC_RUN_ID", "job-a")  # another rank of the same job
        DirectoryLock(tmp_path).acquire().release()
        monkeypatch.setenv("TORCHELASTIC_RUN_ID", "job-b")  # another job
        with pytest.raises(DirectoryBusy, match="in use by pid"):
            DirectoryLock(tmp_path).acquire()
    finally:
        holder.kill()
        holder.wait()
    assert (tmp_path / ".lock.owner").exists()  # the joining rank did not remove the record


def test_each_rank_writes_its_own_buffer_copy(tmp_path, monkeypatch):
    from tensordict import TensorDict

    from torchrl_hdp.data import make_replay_buffer

    ep = TensorDict(observation=torch.randn(6, 5), action=torch.randn(6, 2),
                    objective_contact=torch.zeros(6, 3), batch_size=[6])
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    rb = make_replay_buffer([ep], T_o=2, T_p=4, T_r=2, batch_size=2, storage="memmap",
                            scratch_dir=str(tmp_path / "buffer"), seed=0)
    assert rb.sample()["action"].shape == (2, 4, 2)
    assert not (tmp_path / "buffer").exists() and any((tmp_path / "buffer-rank1").iterdir())


# ----------------------------------------------------------------- 2 ranks vs 1 process
# A Conv1dBlock's conv bias feeds a GroupNorm, which removes it: its gradient is zero up to
# float noise, and Adam turns noise into steps of up to lr each (sign set by the noise, which
# any other summation order changes). Those entries are held to lr_actor * actor steps.
_NORMED_BIAS = re.compile(r"\.block\.0\.bias$")
_NOISE_BOUND = 1e-4 * 4


def _close(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys(), what
    for k in a:
        if _NORMED_BIAS.search(k):
            assert (a[k] - b[k]).abs().max() <= _NOISE_BOUND, f"{what}: {k}"
        elif a[k].is_floating_point():
            torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-6, msg=f"{what}: {k}")
        else:
            assert torch.equal(a[k], b[k]), f"{what}: {k}"


def _logs_close(a, b) -> None:
    assert [(s, n) for s, n, _ in a] == [(s, n) for s, n, _ in b]
    for (s, n, va), (_, _, vb) in zip(a, b):
        assert va == pytest.approx(vb, rel=1e-4, abs=1e-6), (s, n)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The 1-process reference (steps 0-8), and the 2-rank runs of the worker."""
    out = tmp_path_factory.mktemp("ddp")
    eps = ddp_worker.episodes()
    ref = ddp_worker.build(eps, out / "ref")
    ref.fit(stop_at=4)
    (out / "from1").mkdir()
    shutil.copy(out / "ref" / "last.pt", out / "from1" / "last.pt")
    shutil.copy(out / "ref" / "last.pt", out / "ref_step4.pt")
    ref.fit()
    proc = torchrun("train", str(out))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return {"out": out, "eps": eps, "ref": ref, "ddp": torch.load(out / "ddp_result.pt")}


def test_two_ranks_step_as_one_process_in_both_phases(runs):
    ref, ddp = runs["ref"], runs["ddp"]
    names = {n for _, n, _ in ref.logger.rows}
    assert {"loss_guider", "loss_qvalue", "loss_actor_bc", "loss_actor_q"} <= names
    _logs_close(ddp["logs"], ref.logger.rows)  # every logged loss and metric, every step
    _close(ddp["weights"], ddp_worker.weights(ref), "weights after 8 steps")


def test_checkpoints_agree_and_record_the_world_size(runs):
    out = runs["out"]
    two, one = (torch.load(out / f, weights_only=False) for f in ("ddp_step4.pt", "ref_step4.pt"))
    assert (two["world_size"], one["world_size"], two["step"], one["step"]) == (2, 1, 4, 4)
    _close(two["loss"], one["loss"], "loss")
    assert torch.equal(two["sampler"]["generator"], one["sampler"]["generator"])
    assert torch.equal(two["generators"]["action_noise"], one["generators"]["action_noise"])
    assert torch.equal(two["rng"]["torch"], one["rng"]["torch"])
    for name in one["optimizers"]:
        for i, s in one["optimizers"][name]["state"].items():
            _close(two["optimizers"][name]["state"][i], s, f"optimizer {name}")


def test_one_process_checkpoint_resumes_on_two_ranks(runs):
    _logs_close(runs["ddp"]["from1"]["logs"], [r for r in runs["ref"].logger.rows if r[0] > 4])
    _close(runs["ddp"]["from1"]["weights"], ddp_worker.weights(runs["ref"]), "1 -> 2 ranks")


def test_two_rank_checkpoint_resumes_in_one_process(runs):
    out = runs["out"]
    (out / "from2").mkdir()
    shutil.copy(out / "ddp_step4.pt", out / "from2" / "last.pt")
    trainer = ddp_worker.build(runs["eps"], out / "from2", seed_init=123)
    assert trainer.maybe_resume() and trainer.step == 4 and trainer.resumed_world_size == 2
    trainer.fit()
    _close(ddp_worker.weights(trainer), ddp_worker.weights(runs["ref"]), "2 -> 1 process")


def test_rank_0_alone_writes(runs):
    out = runs["out"]
    assert (out / "written_by_rank0.json").exists()
    assert not (out / "written_by_rank1.json").exists()
    assert not list(out.rglob("*.tmp"))


def test_distributed_evaluation_equals_one_process_seed_for_seed(runs):
    for num_envs in (1, 2):  # 3 batches dealt 2 + 1, and 2 batches (one of 2 seeds, one of 1)
        one = ddp_worker.run_eval(num_envs)
        assert [r["seed"] for r in one] == ddp_worker.EVAL_SEEDS
        assert runs["ddp"]["eval"][num_envs] == one


# ----------------------------------------------------------------- a rank killed
@pytest.mark.slow  # two torchrun jobs of 2 processes: ~40 s on a busy 2-core machine
def test_killing_a_rank_ends_the_job_and_the_rerun_resumes(tmp_path):
    env = {**_env(), "DDP_WORKER_PAUSE": "0.3"}
    job = subprocess.Popen([*TORCHRUN, str(HERE / "ddp_worker.py"), "long", str(tmp_path)],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ckpt = tmp_path / "long" / "last.pt"
    try:
        deadline = time.monotonic() + 120
        while not (ckpt.exists() and (tmp_path / "pid1").exists()):
            assert job.poll() is None and time.monotonic() < deadline, job.communicate()[0]
            time.sleep(0.2)
        os.kill(int((tmp_path / "pid1").read_text().split()[0]), signal.SIGKILL)
        killed = time.monotonic()
        log, _ = job.communicate(timeout=90)  # bounded: the job must end by itself
    finally:
        if job.poll() is None:
            job.kill()
    assert job.returncode != 0 and time.monotonic() - killed < 90
    assert "SIGKILL" in log or "Signal 9" in log, log[-3000:]
    saved = torch.load(ckpt, weights_only=False)["step"]
    assert 0 < saved < 40

    rerun = torchrun("long", str(tmp_path))  # the same command
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]
    assert f"rank 0: resumed at step {saved}" in rerun.stdout
    assert "rank 1: done at step 40" in rerun.stdout


# ----------------------------------------------------------------- a recipe under torchrun
# the recipe script as torchrun starts it, with each atomic write of the recipe's run folder
# recorded (the real write still happens) so the test can say which rank wrote what
_RECIPE_WRAPPER = """
import os, runpy, sys
from pathlib import Path

import torchrl_hdp.recipe.checkpoint as checkpoint

real = checkpoint.atomic_path


def recorded(path, *args, **kwargs):
    with open(os.environ["HDP_WRITES"], "a") as f:
        f.write(f"{os.environ.get('RANK')} {Path(path).name}\\n")
    return real(path, *args, **kwargs)


checkpoint.atomic_path = recorded
sys.argv[0] = os.environ["HDP_RECIPE"]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


@pytest.mark.slow  # a 2-rank smoke run of recipes/pusht.py: 1-5 min on a busy 2-core machine
def test_a_two_rank_recipe_prints_and_writes_once(tmp_path):
    out = tmp_path / "run"
    stale = out / "buffer-rank1" / "stale.bin"  # rank 1's buffer copy of an earlier run
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    wrapper = tmp_path / "recipe.py"
    wrapper.write_text(_RECIPE_WRAPPER)
    env = {**_env(), "HDP_WRITES": str(tmp_path / "writes.txt"),
           "HDP_RECIPE": str(HERE.parent / "recipes" / "pusht.py")}
    proc = subprocess.run(
        [*TORCHRUN, str(wrapper), "preset=smoke", f"train.out_dir={out}",
         f"data.root={tmp_path / 'demos'}"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.count("| smoke | 20 |") == 1, proc.stdout  # the results table, once
    assert proc.stdout.count("results: ") == 1
    writes = (tmp_path / "writes.txt").read_text().split("\n")
    assert [w for w in writes if w.endswith("config.yaml")] == ["0 config.yaml"]
    assert (out / "config.yaml").exists() and (out / "eval.json").exists()
    assert not stale.exists() and any((out / "buffer-rank1").iterdir())  # cleared, rewritten
    assert not (out / "buffer").exists()  # no rank used the one-process folder
