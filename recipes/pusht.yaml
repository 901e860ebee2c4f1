# HDP on Push-T. `python recipes/pusht.py --preset cpu [key=value ...]`
# Horizons and thresholds: paper, Table "Hyperparameters for Tasks" (Push-T row).
task:
  obs_dim: 20          # 9 keypoints (x, y) + agent (x, y), Diffusion Policy's low-dim obs
  action_dim: 2
  contact_dim: 3       # [x, y, flag], one finger
  n_fingers: 1
  contact_obs_dims: [18, 19]   # contacts are normalised like the agent's xy
  T_o: 2
  T_p: 16
  T_a: 8
  T_r: 8
  R: 10.0
  tau_l: 3.0           # px
  tau_r_deg: 1.0
  tau_f: 7.5           # px (a quarter of the 30 px end-effector)
  finger_radius: 15.0  # px; minor action noise is clipped to half of it
  max_steps: 300
  contact_scheme: phased   # phased | nearest | none (the paper's OC ablation)
  contact_sensing: collision   # collision (pymunk's, any substep) | distance (the authors':
  contact_margin: 3.0          # px; within finger_radius + margin of the T's outline)
data:
  root: outputs/data/pusht
  n_demos: 200
  seed: 0
  imperfect: false
model:
  down_dims: [128, 256, 512]
  n_res_blocks: 1
  guider_hidden: [1024, 512, 256]
  critic_hidden: [512, 256, 128]
  guider_steps: 100
  actor_steps: 10
  use_guider: true     # false: no-OC (with eta=0, Diffusion Policy)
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
  pretrain_steps: 300000
  actor_steps: 300000
  batch_size: 256
  lr_guider: 0.001
  lr_critic: 0.001
  lr_actor: 0.0001
  weight_decay: 1.0e-06
  warmup_steps: 500
  log_every: 100
  ckpt_every: 1000
  eval_every: 10000
  logger: csv
  out_dir: outputs/pusht
  progress: true
  device: cpu          # cpu, cuda, cuda:N, or auto (a GPU when one is visible)
eval:
  n_seeds: 50          # test seeds 100000 … 100049
  periodic_seeds: 50   # the paper's protocol: 50 initialisations per checkpoint (~70 s each here)
  num_envs: 50         # all 50 test seeds in one BatchedPushTEnv: one policy call per replan
  batched: true        # BatchedPushTEnv: one TorchRL step for num_envs sims (false: SerialEnv)
  parallel: false      # ParallelEnv of single envs instead (worker processes)
  n_rendered: 4        # test episodes drawn to rollouts.png and rerun/*.rrd

presets:
  smoke:               # CI: proves the whole pipeline runs (seconds)
    data: {root: outputs/data/pusht_smoke, n_demos: 2}
    model: {down_dims: [16, 32], guider_hidden: [32, 32], critic_hidden: [32, 32], guider_steps: 10}
    train: {pretrain_steps: 10, actor_steps: 10, batch_size: 8, warmup_steps: 2, log_every: 5,
            ckpt_every: 10, eval_every: 20, out_dir: outputs/pusht_smoke, progress: false}
    eval: {n_seeds: 50, periodic_seeds: 2, num_envs: 25, n_rendered: 2}   # all 50 test seeds, short episodes
    task: {max_steps: 16}
  cpu:                 # this 2-core CPU: a real but small run (see README for the time)
    data: {n_demos: 100}
    model: {down_dims: [32, 64, 128]}
    train: {pretrain_steps: 12000, actor_steps: 13000, batch_size: 64, lr_actor: 0.0003,
            log_every: 50, ckpt_every: 500, eval_every: 1300, out_dir: outputs/pusht_cpu}  # 10 checkpoints
  paper:               # the paper's sizes and steps (a GPU job: on a GPU when one is visible)
    train: {device: auto}
