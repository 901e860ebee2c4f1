# HDP on the robomimic tasks (robosuite Lift / Can / Square) with 3-D conditioning.
#   python recipes/robomimic.py --preset cpu task=can dataset=ph [section.key=value ...]
# Horizons and thresholds: paper, Table "Hyperparameters for Tasks" (Can / Square rows);
# networks and optimisers: Table "Hyperparameters for Networks".
task:
  name: can            # lift | can | square   (shortcut: task=can)
  T_o: 2
  T_p: 16
  T_a: 8
  T_r: 8
  R: 10.0
  tau_l: 0.02          # m: two object poses are "the same subgoal" within 2 cm ...
  tau_r_deg: 10.0      # ... and 10 degrees
  tau_f: 0.004         # m: a finger reached its objective contact (the paper: a quarter of the 0.016 m end-effector)
  finger_radius: 0.008 # m; minor action noise is clipped to half of it
  n_fingers: 2
  contact_dim: 8       # [finger_1 xyz, finger_2 xyz, flag_1, flag_2]
  proprio_dim: 13      # eef position, quaternion xyzw, two fingertip pads (the paper's ProD)
  contact_obs_dims: [7, 8, 9, 10, 11, 12]   # contacts are normalised like the finger pads
  action_key: action10 # stored 10-D action: position, 6-D rotation, gripper (RobosuiteEnv's)
  action_dim: 10
  raw_action: false    # the env takes the 10-D action (true: robosuite's 7-D axis-angle one)
  object_key: object_state   # the object's low-dim state, appended to the observation when
                             # model.point_encoder=none (what Diffusion Policy's low-dim reads)
  max_steps: 400       # rollout limit at evaluation (paper: 400)
  contact_scheme: phased     # phased | nearest | none (the paper's OC ablation)
  contact_sensing: collision # collision (MuJoCo's finger-object contacts) | distance (the
  contact_margin: 0.01       # authors': m, within finger_radius + margin of the object's cloud)
data:
  dataset: ph          # ph (proficient demonstrator) | mh (multi-human style)  (shortcut: dataset=mh)
  root: outputs/data/${task.name}_${data.dataset}   # recipes/robomimic_dataset.py's default folder
  n_demos: null        # null: ph 200, mh 300 (the paper's tasks table)
  seed: 0
  workers: 2           # demo generation processes (only for demos still missing)
model:
  point_encoder: pointnet_hdp   # none | pointnet_hdp | pointnet | pointnet_nobn | pointnet2 |
                                # pointnet2_nobn (pointnet_bn = pointnet): the paper's 3-D
                                # encoder comparison; none = no point cloud, object state instead
  n_points: 1024       # object points (paper's PtN)
  point_embed_dim: 256
  down_dims: [128, 256, 512]
  n_res_blocks: 1
  guider_hidden: [1024, 512, 256]
  critic_hidden: [512, 256, 128]
  guider_steps: 100
  actor_steps: 10
  use_guider: true     # false: no-OC (with loss.eta=0, Diffusion Policy)
  round_contacts: true # hand-off: Guider flags rounded to 0/1, unflagged positions 0
                       # (the authors' predict_subgoal); inference only
loss:
  eta: 0.001
  denoising: oneshot
  gamma: 0.95
  tau: 0.005
  noise: official  # eq. 431's action noise: official (50/25/25 %, mu a std) | paper (minor/major 50/50, mu a variance)
train:
  seed: 0
  schedule: sequential
  pretrain_steps: 300000   # Guider + Critic (paper: 3e5 steps)
  actor_steps: 300000
  actor_epochs: 3000       # when set, actor_steps = epochs x ceil(dataset steps / batch) (paper)
  batch_size: 256
  lr_guider: 0.001
  lr_critic: 0.001
  lr_actor: 0.0001
  weight_decay: 1.0e-06
  warmup_steps: 500
  log_every: 100
  ckpt_every: 1000
  eval_every: 20000
  logger: csv
  out_dir: outputs/robomimic_${task.name}_${data.dataset}
  progress: true
  device: cpu          # cpu, cuda, cuda:N, or auto (a GPU when one is visible)
eval:
  n_seeds: 50          # test seeds 100000 ... 100049, success rate
  periodic_seeds: 50   # the paper's protocol (50 initialisations per checkpoint; ~3 min each at cpu size here)
  num_envs: 10         # envs per SerialEnv (one batched planner call for all of them)
  parallel: false      # ParallelEnv (worker processes) instead of SerialEnv
  n_rendered: 3        # test episodes written to rerun/*.rrd (3-D)
  rendered_points: 256 # object points drawn per step in those files

presets:
  smoke:               # CI: the whole pipeline at toy size (about a minute)
    task: {name: lift, max_steps: 12}
    data: {root: "outputs/data/smoke_${task.name}_${data.dataset}", n_demos: 2, workers: 1}
    model: {n_points: 64, point_embed_dim: 16, down_dims: [16, 32], guider_hidden: [32, 32],
            critic_hidden: [32, 32], guider_steps: 10, actor_steps: 4}
    train: {pretrain_steps: 10, actor_steps: 10, actor_epochs: null, batch_size: 8,
            warmup_steps: 2, log_every: 5, ckpt_every: 10, eval_every: 20,
            out_dir: "outputs/robomimic_smoke_${task.name}_${data.dataset}", progress: false}
    eval: {n_seeds: 5, periodic_seeds: 2, num_envs: 5, n_rendered: 1, rendered_points: 32}
  cpu:                 # this 2-core CPU: a real but small run (see README for the time)
    task: {max_steps: 250}     # the demonstrator needs 99-154 steps on Can
    data: {n_demos: 100}
    model: {n_points: 64, point_embed_dim: 128, down_dims: [32, 64, 128],
            guider_hidden: [256, 256, 128], critic_hidden: [256, 128, 64]}
    train: {pretrain_steps: 1500, actor_steps: 8000, actor_epochs: null, batch_size: 64,
            lr_actor: 0.0003, log_every: 50, ckpt_every: 250, eval_every: 0,
            out_dir: "outputs/robomimic_cpu_${task.name}_${data.dataset}"}
  paper:               # the paper's sizes and steps (a GPU job: on a GPU when one is visible)
    train: {device: auto}
