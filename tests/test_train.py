"""The training loop: resume equals an uninterrupted run, SIGKILL-safe checkpoints, NaN stop."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from torchrl_hdp import Actor, Critic, Guider
from torchrl_hdp.data import ActionNoise, Normaliser, PhasedContacts, make_replay_buffer
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer, atomic_save, cosine_with_warmup

pytest.importorskip("pymunk")
from torchrl_hdp.experts.pusht import PushTExpert  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def episodes():
    expert = PushTExpert(seed=0)
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    return [expert.run_episode(seed=s, max_steps=30).select(*keep) for s in (0, 1)]


def build(episodes, out_dir, init_seed=0, **cfg):
    torch.manual_seed(init_seed)  # different inits must not matter after a resume
    guider = Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=5)
    actor = Actor(20, 2, 3, 2, 8, down_dims=(8, 16))
    critic = Critic(20, 2, 3, 2, 4, hidden_dims=(16,))
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(episodes)
    rb = make_replay_buffer(
        episodes, T_o=2, T_p=8, T_r=4, batch_size=8, storage="tensor", seed=3,
        transforms=[PhasedContacts(T_r=4, R=10.0, tau_l=3.0, tau_r=math.radians(1), tau_f=7.5),
                    norm, ActionNoise(tau_n1=-0.02, tau_n2=0.02, seed=1)],
    )
    config = TrainConfig(seed=0, pretrain_steps=4, actor_steps=4, batch_size=8, warmup_steps=2,
                         log_every=1, ckpt_every=3, out_dir=str(out_dir), progress=False, **cfg)
    loss = HDPLoss(guider, actor, critic, eta=1e-2)
    return Trainer(loss, rb, config, normaliser=norm)


def record(trainer, until):
    losses = []
    while trainer.step < until:
        logs = trainer.train_step(trainer.rb.sample())
        trainer.step += 1
        losses.append({k: v for k, v in logs.items() if k.startswith("loss_")})
        if trainer.step % trainer.cfg.ckpt_every == 0:
            trainer.save_checkpoint()
    return losses


def test_resumed_run_equals_uninterrupted(episodes, tmp_path):
    full = record(build(episodes, tmp_path / "a"), 8)
    assert set(full[0]) == {"loss_guider", "loss_qvalue"}  # sequential: guider+critic first
    assert set(full[-1]) == {"loss_actor_bc", "loss_actor_q"}
    first = build(episodes, tmp_path / "b")
    part = record(first, 3)  # checkpoint written at step 3
    resumed = build(episodes, tmp_path / "b", init_seed=123)
    assert resumed.maybe_resume() and resumed.step == 3
    rest = record(resumed, 8)
    assert part + rest == full  # exactly equal floats, step by step


def test_nan_loss_stops_with_the_name_and_step(episodes, tmp_path):
    trainer = build(episodes, tmp_path)
    record(trainer, 3)
    with torch.no_grad():
        next(trainer.loss.guider_loss.parameters()).fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="loss_guider is nan at step 3"):
        trainer.train_step(trainer.rb.sample())
    assert (tmp_path / "last.pt").exists()  # the last good checkpoint stays


def test_cosine_warmup_shape():
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=2.0)
    sched = cosine_with_warmup(opt, 4, 12)
    lrs = []
    for _ in range(13):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:5] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert abs(lrs[8] - 1.0) < 1e-12 and abs(lrs[12]) < 1e-12  # half-way, end of the cosine


def test_atomic_save_leaves_no_partial_file(tmp_path):
    path = tmp_path / "x.pt"
    atomic_save({"a": torch.ones(2)}, path)

    class Boom:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_save({"a": Boom()}, path)
    assert torch.load(path)["a"].tolist() == [1.0, 1.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.pt"]


def _recipe(out, extra=()):
    cmd = [sys.executable, str(ROOT / "recipes" / "pusht.py"), "--preset", "smoke",
           f"data.root={out}/data", f"train.out_dir={out}/run", "train.pretrain_steps=30",
           "train.actor_steps=30", "train.ckpt_every=5", "train.eval_every=0", *extra]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return cmd, env


def _params(path):
    state = torch.load(path, weights_only=False)
    return state["step"], state["loss"]


def test_sigkill_then_rerun_resumes_to_the_same_model(tmp_path):
    cmd, env = _recipe(tmp_path / "ref")
    subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=600)
    ref_step, ref = _params(tmp_path / "ref" / "run" / "last.pt")
    assert ref_step == 60

    cmd, env = _recipe(tmp_path / "kill")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "kill" / "run" / "last.pt"
    deadline = time.time() + 300
    while time.time() < deadline:
        if ckpt.exists() and _params(ckpt)[0] >= 10:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = _params(ckpt)[0]
    assert 10 <= killed_at < 60, f"killed too late (step {killed_at})"
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, timeout=600)
    assert f"resumed from {ckpt} at step {killed_at}" in out.stdout
    step, resumed = _params(ckpt)
    assert step == 60
    for key, value in ref.items():
        torch.testing.assert_close(resumed[key], value, rtol=0, atol=0, msg=key)


def test_train_steps_make_every_tensor_on_their_inputs_device(episodes, tmp_path):
    """The device contract a GPU run relies on, checked on CPU: with the default device set
    to 'meta', steps of CPU networks on CPU batches still run, so no tensor of a step (losses,
    action noise, optimisers, EMAs, target updates) is made on the default device."""
    trainer = build(episodes, tmp_path)
    batches = [trainer.rb.sample() for _ in range(8)]  # 4 Guider + Critic, then 4 Actor steps
    logs = []
    torch.set_default_device("meta")
    try:
        for batch in batches:
            logs.append(trainer.train_step(batch))
            trainer.step += 1
    finally:
        torch.set_default_device("cpu")
    assert {"loss_guider", "loss_qvalue"} <= set(logs[0]) and "loss_actor_bc" in logs[-1]
    assert all(math.isfinite(v) for step in logs for v in step.values())
    assert all(p.device.type == "cpu" for p in trainer.loss.parameters())


def test_device_option(episodes, tmp_path):
    """'auto' picks a GPU only when one is visible; a device this machine lacks is refused
    when the config is made, naming the key."""
    assert build(episodes, tmp_path, device="auto").device == torch.device(
        "cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="train.device must be .*'cuda'"):
            TrainConfig(device="cuda")
    with pytest.raises(ValueError, match="train.device"):
        TrainConfig(device="gpu0")


def test_periodic_evaluations_count_actor_steps(episodes, tmp_path):
    """pretrain 4 + actor 4 steps, eval_every 2: the protocol's checkpoints are Actor steps 2 and 4
    (global steps 6 and 8), none in the pretraining, whose Actor is untrained."""
    trainer = build(episodes, tmp_path, eval_every=2)
    seen = []
    trainer.eval_fn = lambda tr, step: seen.append(step) or {"score": 0.0}
    trainer.fit()
    assert seen == [6, 8]


def _guide_loop() -> str:
    """The "Training with the losses in your own loop" code block of docs/training_loop.md."""
    text = (ROOT / "docs" / "training_loop.md").read_text()
    section = text[text.index("## Training with the losses in your own loop"):]
    start = section.index("```python\n") + len("```python\n")
    return section[start : section.index("\n```", start)]


def test_the_guides_own_loop_takes_the_trainers_steps(episodes, tmp_path):
    """The hand-written TorchRL loop of docs/training_loop.md (buffer with PhasedContacts +
    normaliser + ActionNoise, HDPLoss, three AdamW, SoftUpdate) and the recipes' Trainer give
    the same per-step losses for a seed, through both phases of the sequential schedule. The
    loop keeps a constant learning rate, so here the Trainer's cosine is replaced by a constant
    one; its optimisers are fused AdamW (the guide's are not): equal to float rounding."""
    code = _guide_loop()
    n_pre, n_all = 3, 6
    sizes = "n_pretrain, n_steps = 1000, 2000"
    assert sizes in code
    code = code.replace(sizes, f"n_pretrain, n_steps = {n_pre}, {n_all}")

    def nets():
        torch.manual_seed(0)
        return (Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=5),
                Actor(20, 2, 3, 2, 16, down_dims=(8, 16)),
                Critic(20, 2, 3, 2, 8, hidden_dims=(16,)))

    guider, actor, critic = nets()
    torch.manual_seed(1)
    scope = {"episodes": episodes, "guider": guider, "actor": actor, "critic": critic}
    exec(compile(code, "docs/training_loop.md", "exec"), scope)
    guide = [{k: float(v) for k, v in out.items() if k.startswith("loss_")}
              for out in scope["history"]]

    guider, actor, critic = nets()
    torch.manual_seed(1)  # the guide builds the loss (twin heads' init) after this
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(episodes)
    rb = make_replay_buffer(episodes, T_o=2, T_p=16, T_r=8, batch_size=256, seed=0, transforms=[
        PhasedContacts(T_r=8, R=10.0, tau_l=3.0, tau_r=0.0175, tau_f=7.5), norm,
        ActionNoise(tau_n1=-0.02, tau_n2=0.02, seed=0)])
    loss = HDPLoss(guider, actor, critic, eta=1e-3, gamma=0.95)
    config = TrainConfig(seed=0, pretrain_steps=n_pre, actor_steps=n_all - n_pre, batch_size=256,
                         warmup_steps=0, out_dir=str(tmp_path), progress=False)
    trainer = Trainer(loss, rb, config, normaliser=norm)
    for name, opt in trainer.optimizers.items():
        trainer.schedulers[name] = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    steps = []
    while trainer.step < config.total_steps:
        logs = trainer.train_step(trainer.rb.sample())
        trainer.step += 1
        steps.append({k: v for k, v in logs.items() if k.startswith("loss_")})
    assert [set(s) for s in steps] == [set(s) for s in guide]
    assert set(steps[0]) == {"loss_guider", "loss_qvalue"}
    assert set(steps[-1]) == {"loss_actor_bc", "loss_actor_q"}
    for mine, theirs in zip(steps, guide):
        for key in mine:
            assert mine[key] == pytest.approx(theirs[key], rel=1e-4, abs=1e-6), key


def test_trainer_takes_the_buffers_action_noise(episodes, tmp_path):
    """The critic's noise is the buffer's ActionNoise (its generator goes into checkpoints); a
    noise the Trainer would apply itself is refused, so the step stays loss(rb.sample())."""
    trainer = build(episodes, tmp_path)
    on_buffer = [t for t in trainer.rb._transform if isinstance(t, ActionNoise)]
    assert trainer.action_noise is on_buffer[0]
    with pytest.raises(ValueError, match="not a transform of the replay buffer"):
        Trainer(trainer.loss, trainer.rb, trainer.cfg,
                action_noise=ActionNoise(tau_n1=-0.1, tau_n2=0.1, seed=0))
