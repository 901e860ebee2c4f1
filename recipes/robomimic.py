"""Train and evaluate HDP on the robomimic tasks (robosuite Lift / Can / Square), end to end.

    python recipes/robomimic.py --preset smoke|cpu|paper task=lift|can|square dataset=ph|mh \
        [model.point_encoder=none|pointnet_hdp|pointnet|pointnet2|...] [section.key=value ...]

1. demonstrations: the scripted robosuite demonstrators (``recipes/robomimic_dataset.py``;
   ``ph`` = proficient, ``mh`` = multi-human style), generated where missing (resumable), or a
   real robomimic HDF5 file labelled by ``recipes/robomimic_import.py`` (``data.root=<folder>``);
2. replay buffer of HDP tuples: phased objective contacts (2 fingers, SE(3) object poses)
   labelled on write; min-max normalisation and the object point cloud of each frame (the stored
   object-frame cloud moved with the object pose) on sample;
3. Guider + Critic, then the Actor against the frozen Critic, with EMA weights, checkpoints that
   resume, csv logs (:class:`torchrl_hdp.train.Trainer`, shared with ``recipes/pusht.py``);
4. evaluation: success rate over the 50 test seeds (``RobosuiteEnv`` in a ``SerialEnv``),
   ``<out_dir>/eval.json``, a table on stdout and 3-D rerun files of a few test episodes.

``model.point_encoder`` is the paper's 3-D encoder comparison (``none`` conditions on the
object's low-dim state instead of a point cloud); ``model.use_guider=false loss.eta=0`` is the
Diffusion Policy baseline. Running the same command again resumes from ``<out_dir>/last.pt``.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import CatFrames, CatTensors, Compose, EnvBase, TransformedEnv, UnsqueezeTransform
from torchrl.envs.transforms import Transform

from torchrl_hdp import Actor, Critic, Guider
from torchrl_hdp.data import (
    ActionNoise,
    Normaliser,
    PhasedContacts,
    load_dataset,
    load_meta,
    make_replay_buffer,
)
from torchrl_hdp.envs.rotation import quat_to_matrix
from torchrl_hdp.eval import EnvPolicy, evaluate, test_seeds, write_json
from torchrl_hdp.nets.pointnet import POINT_ENCODERS
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import Trainer

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402
from _common import make_planner, make_trainer, parse_cli, sense_contacts, start_run  # noqa: E402

HERE = Path(__file__).resolve().parent
TASKS = ("lift", "can", "square")
DATASETS = {"ph": "proficient", "mh": "multi_human"}
DEFAULT_DEMOS = {"ph": 200, "mh": 300}  # the paper's tasks table
#: the paper's name for the standard PointNet with BatchNorm
ENCODER_ALIASES = {"pointnet_bn": "pointnet"}
SHORTCUTS = {"task": "task.name", "dataset": "data.dataset"}


def load_config(
    preset: str, overrides: list[str], config: str | Path = HERE / "robomimic.yaml",
    tasks: tuple[str, ...] = TASKS,
) -> DictConfig:
    """The YAML defaults (``config``: ``robomimic.yaml``, or ``tilt.yaml`` for
    ``recipes/tilt.py``), merged with a preset and ``key=value`` overrides, then validated
    (``task.name`` one of ``tasks``).

    Example:
        >>> cfg = load_config("smoke", ["task.name=square"])
        >>> cfg.task.name, cfg.data.root
        ('square', 'outputs/data/smoke_square_ph')
    """
    cfg = _common.load_config(config, preset, overrides)
    t, d, m = cfg.task, cfg.data, cfg.model
    if t.name not in tasks:
        raise SystemExit(f"unknown task {t.name!r}; valid tasks: {list(tasks)}")
    if d.dataset not in DATASETS:
        raise SystemExit(f"unknown dataset {d.dataset!r}; valid datasets: {list(DATASETS)} "
                         f"(ph = proficient, mh = multi-human)")
    point_encoder(cfg)  # validates the name
    if not m.use_guider and cfg.loss.eta > 0:
        raise SystemExit("model.use_guider=false needs loss.eta=0 (the no-OC Critic is not "
                         "built); use both for the Diffusion Policy baseline")
    return cfg


def point_encoder(cfg: DictConfig) -> str | None:
    """The point-cloud encoder's library name, or ``None`` for ``model.point_encoder=none``.

    Example:
        >>> point_encoder(OmegaConf.create({"model": {"point_encoder": "pointnet_bn"}}))
        'pointnet'
    """
    name = str(cfg.model.point_encoder)
    if name.lower() in ("none", "null"):
        return None
    name = ENCODER_ALIASES.get(name, name)
    if name not in POINT_ENCODERS:
        valid = ["none", *POINT_ENCODERS, *ENCODER_ALIASES]
        raise SystemExit(f"unknown model.point_encoder {cfg.model.point_encoder!r}; valid: "
                         f"{valid}")
    return name


def observation_dim(cfg: DictConfig, object_dim: int) -> int:
    """Low-dim observation size: proprioception, plus the object state when there is no cloud."""
    return cfg.task.proprio_dim + (object_dim if point_encoder(cfg) is None else 0)


def make_modules(cfg: DictConfig, obs_dim: int) -> tuple[Guider | None, Actor, Critic | None]:
    t, m = cfg.task, cfg.model
    enc = point_encoder(cfg)
    pc = dict(point_cloud=enc is not None, point_encoder=enc or "pointnet_hdp",
              point_embed_dim=m.point_embed_dim)
    contact_dim = t.contact_dim if m.use_guider else 0
    guider = Guider(obs_dim, t.contact_dim, t.T_o, hidden_dims=tuple(m.guider_hidden),
                    num_diffusion_steps=m.guider_steps, **pc) if m.use_guider else None
    actor = Actor(obs_dim, t.action_dim, contact_dim, t.T_o, t.T_p,
                  down_dims=tuple(m.down_dims), n_res_blocks=m.n_res_blocks,
                  num_diffusion_steps=m.actor_steps, **pc)
    critic = Critic(obs_dim, t.action_dim, contact_dim, t.T_o, t.T_r,
                    hidden_dims=tuple(m.critic_hidden), **pc) if cfg.loss.eta > 0 else None
    return guider, actor, critic


class ObjectPointCloud(Transform):
    """Sample-time transform: the object point cloud of every observation frame.

    The dataset stores the cloud once, in the object frame (``object_points.npy``); frame ``t``'s
    world cloud is ``R(q_t) p + x_t`` with ``object_pose = [x, q (xyzw)]``, the same rigid motion
    :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` applies (point ``i`` is the same material
    point in every frame, as the modified PointNet's per-point stacking assumes). Writes
    ``point_cloud`` (B, T_o, N, 3) from ``object_pose`` (B, T_o, 7), and the ``next`` one.
    ``points`` of shape (E, N, 3) are one cloud per episode (Tilt's box changes size): sample
    ``b`` takes cloud ``episode[b]`` (the replay buffer's ``episode`` entry, shared by its
    ``next`` window).

    Example:
        >>> from tensordict import TensorDict
        >>> t = ObjectPointCloud(torch.tensor([[1.0, 0.0, 0.0]]))
        >>> pose = torch.tensor([0.0, 0.0, 0.5, 0.0, 0.0, 0.7071068, 0.7071068]).expand(1, 2, 7)
        >>> cloud = t(TensorDict(object_pose=pose, batch_size=[1]))["point_cloud"]
        >>> cloud.shape, [round(v, 4) + 0.0 for v in cloud[0, 0, 0].tolist()]
        (torch.Size([1, 2, 1, 3]), [0.0, 1.0, 0.5])
    """

    def __init__(self, points: torch.Tensor, pose_key: str = "object_pose",
                 out_key: str = "point_cloud", episode_key: str = "episode") -> None:
        super().__init__(in_keys=[pose_key], out_keys=[out_key])
        points = torch.as_tensor(points, dtype=torch.float32)
        if points.ndim not in (2, 3) or points.shape[-1] != 3:
            raise ValueError(f"points must be (N, 3) or (episodes, N, 3), got "
                             f"{tuple(points.shape)}")
        self.register_buffer("points", points)
        self.pose_key, self.out_key, self.episode_key = pose_key, out_key, episode_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        for prefix in ((), ("next",)):
            key = (*prefix, self.pose_key)
            if key not in tensordict.keys(include_nested=True):
                continue
            pose = tensordict.get(key)
            rot = quat_to_matrix(pose[..., 3:7])
            if self.points.ndim == 2:
                cloud = torch.einsum("...ij,nj->...ni", rot, self.points)
            else:  # (B,) episode ids -> (B, 1, N, 3) clouds, broadcast over the T_o frames
                episode = tensordict.get(self.episode_key)
                pts = self.points[episode].reshape(*episode.shape, *[1] * (rot.ndim - 2 -
                                                   episode.ndim), *self.points.shape[1:])
                cloud = torch.einsum("...ij,...nj->...ni", rot, pts)
            tensordict.set((*prefix, self.out_key), cloud + pose[..., None, :3])
        return tensordict

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


def make_data(cfg: DictConfig):
    from robomimic_dataset import generate

    t, d, m = cfg.task, cfg.data, cfg.model
    n = int(d.n_demos) if d.n_demos is not None else DEFAULT_DEMOS[d.dataset]
    root = Path(d.root)
    check_meta(root, cfg)
    # the generator keeps exactly its ``n`` first demos (it deletes the rest): never ask a
    # folder that already holds more for fewer
    meta = load_meta(root) if (root / "meta.json").exists() else {}
    have = int(meta.get("n_demos", 0))
    if meta.get("source") == "robomimic_hdf5":  # recipes/robomimic_import.py: nothing to generate
        n = min(n, have)
    else:
        generate(root, t.name, DATASETS[d.dataset], max(n, have), data_seed=d.seed,
                 workers=d.workers, log=print if cfg.train.progress else None)
    check_meta(root, cfg)
    raw = load_dataset(root)[:n]
    check_dataset(raw, root, cfg)
    enc = point_encoder(cfg)
    episodes = []
    for ep in raw:
        obs = ep["observation"]
        if enc is None:
            obs = torch.cat([obs, ep[t.object_key]], -1)
        episodes.append(ep.select("fingers", "in_contact", "object_pose").set(
            "observation", obs).set("action", ep[t.action_key]))
    if t.contact_sensing != "collision":  # the whole stored cloud: the rule's resolution
        episodes = sense_contacts(episodes, t.contact_sensing, load_points(root, n, None),
                                  radius=t.finger_radius, margin=t.contact_margin)
    normaliser = Normaliser(n_fingers=t.n_fingers, contact_obs_dims=list(t.contact_obs_dims))
    normaliser.fit(episodes)
    labeller = PhasedContacts(T_r=t.T_r, R=t.R, tau_l=t.tau_l, tau_r=math.radians(t.tau_r_deg),
                              tau_f=t.tau_f, scheme=t.contact_scheme, quat_order="xyzw")
    transforms: list[Transform] = [labeller, normaliser]
    if enc is not None:
        points = load_points(root, n, int(m.n_points))
        transforms.append(ObjectPointCloud(torch.from_numpy(points)))
    # the buffer is derived from the episodes: rebuilt from scratch on every (re)start
    scratch = Path(cfg.train.out_dir) / "buffer"
    shutil.rmtree(scratch, ignore_errors=True)
    rb = make_replay_buffer(
        episodes, T_o=t.T_o, T_p=t.T_p, T_r=t.T_r, batch_size=cfg.train.batch_size,
        storage="memmap", scratch_dir=str(scratch), transforms=transforms, seed=cfg.train.seed,
        observation_keys=("observation", "object_pose"),
    )
    # minor noise is clipped to half a finger radius, per action dimension in that dimension's
    # normalised units (eq. 431; the authors' per-dimension scale)
    half = 0.5 * t.finger_radius * normaliser.act_scale.detach().float()
    noise = None
    if cfg.loss.eta > 0:  # a critic to train: its noised copy (critic-only entries)
        noise = ActionNoise(tau_n1=-half, tau_n2=half, reading=cfg.loss.noise, seed=cfg.train.seed)
        rb.append_transform(noise)
    object_dim = int(raw[0][t.object_key].shape[-1])
    return episodes, rb, normaliser, noise, object_dim


def load_points(root: Path, n_episodes: int, n_points: int | None) -> np.ndarray:
    """The object-frame cloud of the dataset (N, 3), or one per episode (E, N, 3) for a task
    whose object changes shape (``meta.json``'s ``object_points`` names per-episode files).

    The stored points are i.i.d. samples over the surface: the first ``n_points`` are a
    subsample (``None``: all of them). A missing file or too few points is an error naming the
    file.
    """
    from robomimic_dataset import episode_points_path

    per_episode = "<k>" in str(load_meta(root).get("object_points", ""))
    files = ([episode_points_path(root, k) for k in sorted(_episode_ids(root))[:n_episodes]]
             if per_episode else [root / "object_points.npy"])
    clouds = []
    for f in files:
        if not f.exists():
            raise SystemExit(f"{f} is missing: the object cloud of "
                             f"{'that episode' if per_episode else 'the dataset'}")
        pts = np.load(f)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < (n_points or 1):
            raise SystemExit(f"{f} holds points of shape {pts.shape}; model.n_points={n_points} "
                             "needs at least that many (N, 3) rows")
        clouds.append(pts[:n_points])
    return np.stack(clouds) if per_episode else clouds[0]


def _episode_ids(root: Path) -> list[int]:
    """Episode numbers on disk (``episodes/episode_<k>``), the order ``load_dataset`` reads."""
    return [int(p.name.split("_")[1]) for p in (root / "episodes").glob("episode_*")
            if p.name.split("_")[1].isdigit()]


def check_meta(root: Path, cfg: DictConfig) -> None:
    """A folder generated for another task or dataset is an error naming both."""
    if not (root / "meta.json").exists():
        return
    meta = load_meta(root)
    want = {"task": cfg.task.name, "mode": DATASETS[cfg.data.dataset]}
    for key, value in want.items():
        if meta.get(key) != value:
            raise SystemExit(f"{root}: meta.json names {key}={meta.get(key)!r}, this run wants "
                             f"{value!r} (task={cfg.task.name} dataset={cfg.data.dataset}); "
                             f"use another data.root")


def check_dataset(episodes: list, root: Path, cfg: DictConfig) -> None:
    """Episodes with missing keys or other per-step shapes are an error naming what differs."""
    t = cfg.task
    if not episodes:
        raise SystemExit(f"{root}: no episodes")
    want = {"observation": (t.proprio_dim,), t.action_key: (t.action_dim,),
            "fingers": (t.n_fingers, 3), "in_contact": (t.n_fingers,), "object_pose": (7,)}
    need = [*want, t.object_key] if point_encoder(cfg) is None else list(want)
    for i, ep in enumerate(episodes):
        for key in need:
            if key not in ep.keys():
                raise SystemExit(f"{root}: episode {i} has no {key!r} (keys: {sorted(ep.keys())})")
        for key, shape in want.items():
            if tuple(ep[key].shape[1:]) != shape:
                raise SystemExit(f"{root}: episode {i} {key!r} has per-step shape "
                                 f"{tuple(ep[key].shape[1:])}, the config expects {shape}")


def make_env_fn(cfg: DictConfig, n_points: int | None = None):
    """``seed -> env``: a ``RobosuiteEnv`` whose per-env transforms give the policy its inputs.

    With a point cloud: the cloud's last T_o frames, stacked as (T_o, N, 3) (the recipe-level
    ``observation_history`` windows ``observation`` only, on the last dim). Without: the object
    state appended to ``observation``.
    """
    from torchrl_hdp.envs.robosuite import RobosuiteEnv

    t, m = cfg.task, cfg.model
    enc = point_encoder(cfg)

    def make_env(seed: int) -> EnvBase:
        env = RobosuiteEnv(t.name, seed=seed, point_cloud=enc is not None,
                           n_points=n_points or m.n_points, max_steps=t.max_steps,
                           raw_action=bool(t.raw_action))
        if enc is None:
            # sort=False: proprioception first, as in the training data (CatTensors sorts keys)
            tr = CatTensors(in_keys=["observation", t.object_key], out_key="observation",
                            del_keys=False, sort=False)
        else:
            tr = Compose(UnsqueezeTransform(-3, in_keys=["point_cloud"]),
                         CatFrames(t.T_o, dim=-3, in_keys=["point_cloud"]))
        return TransformedEnv(env, tr)

    return make_env


def make_eval(cfg: DictConfig, normaliser: Normaliser):
    t, e = cfg.task, cfg.eval
    make_env = make_env_fn(cfg)

    def planner(trainer: Trainer) -> EnvPolicy:
        return make_planner(trainer, normaliser, t.T_a, n_fingers=t.n_fingers,
                            round_contacts=cfg.model.round_contacts)

    def run(trainer: Trainer, seeds: list[int]) -> dict:
        return evaluate(planner(trainer).multistep(), make_env, seeds, T_o=t.T_o,
                        max_steps=t.max_steps, num_envs=e.num_envs, parallel=e.parallel)

    def periodic(trainer: Trainer, step: int) -> dict[str, float]:
        res = run(trainer, test_seeds(e.periodic_seeds))
        return {"success_rate": res["success_rate"], "score": res["score"]}

    return run, periodic, planner, make_env


def visualise(cfg: DictConfig, trainer: Trainer, planner, make_env, out: Path) -> list[Path]:
    """Training curves (.rrd, PNG) and a few re-rolled test episodes in 3-D (.rrd)."""
    from torchrl_hdp.viz import log_training_curves, plot_training_curves
    from torchrl_hdp.viz.rerun_3d import log_robosuite_rollout

    t, e = cfg.task, cfg.eval
    log_training_curves(out / "logs", out / "training_curves.rrd")
    plot_training_curves(out / "logs", out / "training_curves.png")
    seeds = test_seeds(e.n_rendered)
    if not seeds:  # eval.n_rendered=0: curves only
        return []
    rollouts = evaluate(planner(trainer).multistep(), make_env, seeds, T_o=t.T_o,
                        max_steps=t.max_steps, num_envs=len(seeds),
                        return_rollouts=True)["rollouts"]
    return [log_robosuite_rollout(rollouts, out / "rerun" / f"eval_seed{seed}.rrd", episode=i,
                                  T_o=t.T_o, T_a=t.T_a, max_points=e.rendered_points,
                                  application_id=f"torchrl_hdp_{t.name}")
            for i, seed in enumerate(seeds)]


def main(argv: list[str] | None = None, config: str | Path = HERE / "robomimic.yaml",
         doc: str | None = __doc__, tasks: tuple[str, ...] = TASKS) -> dict:
    """Run the recipe: ``argv`` as on the command line, ``config`` the YAML defaults."""
    preset, overrides = parse_cli(argv, doc, shortcuts=SHORTCUTS)
    cfg = load_config(preset, overrides, config, tasks)
    lock, state = start_run(cfg)  # refuses a busy folder or another run's checkpoint up front
    try:
        return train_and_evaluate(cfg, preset, state)
    finally:
        lock.release()


def train_and_evaluate(cfg: DictConfig, preset: str, state: dict | None) -> dict:
    """Train (or resume from ``state``, the checkpoint :func:`start_run` read) and evaluate."""
    out = Path(cfg.train.out_dir)
    torch.manual_seed(cfg.train.seed)

    t0 = time.perf_counter()
    episodes, rb, normaliser, noise, object_dim = make_data(cfg)
    guider, actor, critic = make_modules(cfg, observation_dim(cfg, object_dim))
    loss = HDPLoss(guider, actor, critic, eta=cfg.loss.eta, denoising=cfg.loss.denoising,
                   gamma=cfg.loss.gamma, tau=cfg.loss.tau)
    run_eval, periodic, planner, make_env = make_eval(cfg, normaliser)
    section = OmegaConf.to_container(cfg.train, resolve=True)
    epochs = section.pop("actor_epochs")
    if epochs:  # the paper counts the Actor's training in epochs over the dataset
        n_steps = sum(ep.shape[0] for ep in episodes)
        section["actor_steps"] = int(epochs) * math.ceil(n_steps / section["batch_size"])
    trainer = make_trainer(cfg, loss, rb, normaliser, noise, periodic, train_section=section,
                           episodes=episodes, state=state)
    trainer.fit()
    train_time = time.perf_counter() - t0

    t1 = time.perf_counter()
    final = run_eval(trainer, test_seeds(cfg.eval.n_seeds))
    result = {
        "preset": preset, "task": cfg.task.name, "dataset": cfg.data.dataset,
        "point_encoder": str(cfg.model.point_encoder), "use_guider": bool(cfg.model.use_guider),
        "eta": float(cfg.loss.eta), "steps": trainer.step, "demos": len(episodes),
        "train_seconds": round(train_time, 1), "eval_seconds": round(time.perf_counter() - t1, 1),
        "success_rate": final["success_rate"], "score": final["score"],
        "periodic": trainer.eval_history, "per_seed": final["per_seed"],
    }
    write_json(result, out / "eval.json")
    visualise(cfg, trainer, planner, make_env, out)
    print(f"\n| preset | task | dataset | point encoder | steps | demos | test seeds | success |"
          f"\n|---|---|---|---|---|---|---|---|"
          f"\n| {preset} | {cfg.task.name} | {cfg.data.dataset} | {cfg.model.point_encoder} | "
          f"{trainer.step} | {len(episodes)} | {cfg.eval.n_seeds} | "
          f"{final['success_rate']:.2f} |")
    print(f"results: {out / 'eval.json'}; logs: {out / 'logs'}; 3-D rollouts: {out / 'rerun'}")
    return result


if __name__ == "__main__":
    main()
