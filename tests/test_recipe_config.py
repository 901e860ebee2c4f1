"""The builder's configs: composition by task, method and preset, and its errors.

Expectations come from the paper's tables and from the meaning each choice had before the
builder (``method=dp`` was ``model.use_guider=false loss.eta=0``), not from the code's output.
"""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from torchrl_hdp.recipe import CONFIG_DIR, PRESETS, TASKS, compose, parse_cli
from torchrl_hdp.recipe.config import _load


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("preset", PRESETS)
def test_dp_is_hdp_without_guider_and_critic(task, preset):
    dp = _plain(compose(task, "dp", preset))
    by_hand = _plain(compose(task, "hdp", preset, ["model.use_guider=false", "loss.eta=0"]))
    assert dp == by_hand
    assert dp["model"]["use_guider"] is False and dp["loss"]["eta"] == 0


@pytest.mark.parametrize("task", TASKS)
def test_every_task_composes_at_every_preset(task):
    for preset in PRESETS:
        cfg = compose(task, "hdp", preset)
        assert cfg.task.name == task
        assert 1 <= cfg.task.T_a <= cfg.task.T_p - cfg.task.T_o + 1


def test_papers_horizons_by_task():
    """The paper's "Hyperparameters for Tasks": 2/16/8/8 everywhere but Tilt's 2/4/2/2."""
    for task in ("pusht", "lift", "can", "square"):
        t = compose(task).task
        assert (t.T_o, t.T_p, t.T_a, t.T_r) == (2, 16, 8, 8), task
    t = compose("tilt").task
    assert (t.T_o, t.T_p, t.T_a, t.T_r, t.max_steps) == (2, 4, 2, 2, 200)


def test_presets_by_task():
    """Each preset's shared part and its per-task part both land (the old presets' values)."""
    smoke = compose("can", "hdp", "smoke")
    assert (smoke.data.n_demos, smoke.train.batch_size, smoke.model.n_points) == (2, 8, 64)
    assert smoke.data.root == "outputs/data/smoke_can_ph"
    assert smoke.train.out_dir == "outputs/robomimic_smoke_can_ph"
    assert compose("tilt", "hdp", "smoke").eval.n_seeds == 3
    assert compose("pusht", "hdp", "smoke").eval.num_envs == 25
    cpu = compose("pusht", "hdp", "cpu")
    assert (cpu.train.pretrain_steps, cpu.train.actor_steps, cpu.train.out_dir) == (
        12000, 13000, "outputs/pusht_cpu")
    assert compose("can", "hdp", "cpu").task.max_steps == 250  # robomimic tasks only
    assert compose("tilt", "hdp", "cpu").task.max_steps == 200
    assert compose("square", "hdp", "paper").train.device == "auto"


def test_cpu_long_is_tilts_learning_curve_preset():
    """Issue 20 item 8: the `cpu` networks with LeRobot's two residual blocks per level, 200
    demos, 20 000-30 000 Actor steps (what fits 2 h here) with 3-4 evaluations of 50 seeds; the
    same for Diffusion Policy."""
    cpu = compose("tilt", "hdp", "cpu")
    for method in ("hdp", "dp"):
        cfg = compose("tilt", method, "cpu_long")
        m, tr = cfg.model, cfg.train
        assert (list(m.down_dims), m.n_res_blocks) == ([32, 64, 128], 2)
        assert (cfg.data.n_demos, tr.actor_epochs) == (200, None)
        assert 20000 <= tr.actor_steps <= 30000
        assert tr.actor_steps % tr.eval_every == 0 and tr.actor_steps // tr.eval_every in (3, 4)
        assert (cfg.eval.periodic_seeds, cfg.eval.n_seeds, cfg.task.max_steps) == (50, 50, 200)
        assert (tr.batch_size, tr.lr_actor, tr.out_dir) == (64, 3e-4, "outputs/tilt_cpu_long")
        for key in ("n_points", "point_embed_dim", "guider_hidden", "critic_hidden"):
            assert m[key] == cpu.model[key], key  # the cpu preset's cloud, Guider and Critic
    assert compose("tilt", "dp", "cpu_long").train.pretrain_steps > 0  # the Trainer skips it
    # each of the preset's keys is set by one of its files only
    files = [CONFIG_DIR / "preset" / "cpu_long.yaml",
             *sorted((CONFIG_DIR / "preset" / "cpu_long").glob("*.yaml"))]
    keys = [k for f in files for k, _ in _leaves(OmegaConf.to_container(OmegaConf.load(f)))]
    assert len(keys) == len(set(keys)), keys


def test_one_place_for_each_value():
    """No file sets a key to the value the files beneath it already give it: a task file
    repeats nothing of base.yaml or its defaults, a preset file nothing of the task's."""
    for task in TASKS:
        chain: list[str] = []
        below = OmegaConf.merge(OmegaConf.load(CONFIG_DIR / "base.yaml"),
                                _load(f"task/{task}", chain))
        for name in chain:
            layer = OmegaConf.load(CONFIG_DIR / "task" / f"{name}.yaml")
            layer.pop("defaults", None)
            parents: list[str] = []
            under = OmegaConf.merge(OmegaConf.load(CONFIG_DIR / "base.yaml"), *[
                _load(str(d), parents) for d in OmegaConf.load(
                    CONFIG_DIR / "task" / f"{name}.yaml").get("defaults", [])])
            _assert_new(layer, under, f"task/{name}.yaml")
        for preset in PRESETS:
            shared = CONFIG_DIR / "preset" / f"{preset}.yaml"
            _assert_new(OmegaConf.load(shared), below, f"{shared} ({task})")
            # a task's preset file sits over the preset's shared file (it may undo it)
            over = OmegaConf.merge(below, OmegaConf.load(shared))
            for path in (CONFIG_DIR / "preset" / preset / f"{n}.yaml" for n in chain):
                if path.exists():
                    _assert_new(OmegaConf.load(path), over, f"{path} ({task})")


def _assert_new(layer, under, where: str) -> None:
    under = OmegaConf.to_container(under, resolve=False)  # ${...} compared as written
    for key, new in _leaves(OmegaConf.to_container(layer, resolve=False)):
        old = under
        for part in key.split("."):
            old = old.get(part, "<absent>") if isinstance(old, dict) else "<absent>"
        assert old != new, f"{where}: {key}={new} repeats a default"


def _leaves(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        out += _leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else [(f"{prefix}{k}", v)]
    return out


def test_unknown_choices_list_the_valid_ones():
    with pytest.raises(SystemExit, match=r"unknown task 'stack'; valid tasks: \['pusht'"):
        compose("stack")
    with pytest.raises(SystemExit, match=r"unknown method 'bc'; valid methods: \['hdp', 'dp'\]"):
        compose("pusht", "bc")
    with pytest.raises(SystemExit,
                       match=r"valid presets: \['cpu', 'cpu_long', 'paper', 'smoke'\]"):
        compose("pusht", "hdp", "fast")
    with pytest.raises(SystemExit, match=r"unknown config key 'model.point_encoder' "
                                         r"\(from the command line\)"):
        compose("pusht", "hdp", "cpu", ["model.point_encoder=none"])  # Push-T has no cloud
    with pytest.raises(SystemExit, match=r"unknown config section 'trian'.*valid sections: "
                                         r"\['data', 'eval', 'loss', 'model', 'task', 'train'\]"):
        compose("can", "hdp", "cpu", ["trian.seed=1"])


def test_cli_choices_and_shortcuts():
    assert parse_cli(["--preset", "smoke", "method=dp"], task="pusht") == (
        "pusht", "dp", "smoke", [])
    assert parse_cli(["preset=paper", "preset=smoke"], task="tilt")[2] == "smoke"  # last wins
    assert parse_cli(["dataset=mh", "train.seed=2"], task="can")[3] == [
        "data.dataset=mh", "train.seed=2"]
    with pytest.raises(SystemExit, match="must look like section.key=value"):
        parse_cli(["seed"], task="pusht")
    with pytest.raises(SystemExit, match=r"valid tasks: \['tilt'\]"):
        parse_cli(["task=can"], task="tilt", tasks=("tilt",))


def test_configs_ship_with_the_package():
    from pathlib import Path

    import tomllib

    root = Path(__file__).resolve().parents[1]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["torchrl_hdp.recipe"]
    shipped = {p for pattern in patterns for p in CONFIG_DIR.parent.glob(pattern)}
    assert set(CONFIG_DIR.rglob("*.yaml")) == shipped


def test_pusht_signature_keeps_old_checkpoints_resumable():
    """Push-T runs written before the builder have no task.name in their checkpoint signature;
    the robosuite tasks always had one (it tells a can checkpoint from a lift one)."""
    from torchrl_hdp.recipe import signature_of

    assert "name" not in signature_of(compose("pusht"))["task"]
    assert signature_of(compose("can"))["task"]["name"] == "can"
    assert "round_contacts" not in signature_of(compose("tilt"))["model"]  # inference only
