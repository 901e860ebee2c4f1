# HDP on Tilt (paper §VII-A-2): push a box too large to grasp to the wall, tilt it up, pinch it
# from the side and lift it. Same pipeline as robomimic.yaml (recipes/robomimic.py's functions);
#   python recipes/tilt.py --preset cpu [section.key=value ...]
# Horizons and thresholds: paper, Table "Hyperparameters for Tasks" (Tilt row: T_o/T_p/T_a/T_r =
# 2/4/2/2, tau_l 2 cm, tau_r 10 deg); 200 demonstrations of at most 200 steps, 1024 points.
task:
  name: tilt
  T_o: 2
  T_p: 4
  T_a: 2
  T_r: 2
  R: 10.0
  tau_l: 0.02          # m: two box poses are "the same subgoal" within 2 cm ...
  tau_r_deg: 10.0      # ... and 10 degrees
  tau_f: 0.004         # m: a finger reached its objective contact (the paper: a quarter of the 0.016 m end-effector)
  finger_radius: 0.008 # m; minor action noise is clipped to half of it
  n_fingers: 2
  contact_dim: 8       # [finger_1 xyz, finger_2 xyz, flag_1, flag_2]
  proprio_dim: 13      # eef position, quaternion xyzw, two fingertip pads (the paper's ProD)
  contact_obs_dims: [7, 8, 9, 10, 11, 12]
  # The paper predicts Tilt's 7-D Pos+AA+Close action; the demonstrator's downward hand sits at
  # axis-angle's |angle| = pi discontinuity (the axis flips sign), so the Actor predicts the
  # 10-D layout of the other 3-D tasks (position, 6-D rotation, gripper) instead.
  action_key: action10
  action_dim: 10
  raw_action: false
  object_key: object_state
  max_steps: 200       # rollout limit at evaluation (paper: 200)
  contact_scheme: phased
  contact_sensing: collision # collision | distance (the authors' rule, see robomimic.yaml)
  contact_margin: 0.01
data:
  dataset: ph          # one demonstrator (the paper's 200 automated demos)
  root: outputs/data/tilt_ph   # recipes/robomimic_dataset.py --task tilt's default folder
  n_demos: 200
  seed: 0
  workers: 2
model:
  point_encoder: pointnet_hdp
  n_points: 1024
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
  pretrain_steps: 300000
  actor_steps: 300000
  actor_epochs: 3000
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
  out_dir: outputs/tilt_${data.dataset}
  progress: true
  device: cpu          # cpu, cuda, cuda:N, or auto (a GPU when one is visible)
eval:
  n_seeds: 50          # test seeds 100000 ... 100049, success rate
  periodic_seeds: 50   # the paper's protocol (50 initialisations per checkpoint; ~3 min each at cpu size here)
  num_envs: 10
  parallel: false
  n_rendered: 3        # test episodes written to rerun/*.rrd (3-D)
  rendered_points: 256

presets:
  smoke:               # CI: the whole pipeline at toy size
    task: {max_steps: 12}
    data: {root: "outputs/data/smoke_tilt", n_demos: 2, workers: 1}
    model: {n_points: 64, point_embed_dim: 16, down_dims: [16, 32], guider_hidden: [32, 32],
            critic_hidden: [32, 32], guider_steps: 10, actor_steps: 4}
    train: {pretrain_steps: 10, actor_steps: 10, actor_epochs: null, batch_size: 8,
            warmup_steps: 2, log_every: 5, ckpt_every: 10, eval_every: 20,
            out_dir: "outputs/tilt_smoke", progress: false}
    eval: {n_seeds: 3, periodic_seeds: 2, num_envs: 3, n_rendered: 1, rendered_points: 32}
  cpu:                 # this 2-core CPU: a real but small run (see README for the time)
    data: {n_demos: 100}
    model: {n_points: 64, point_embed_dim: 128, down_dims: [32, 64, 128],
            guider_hidden: [256, 256, 128], critic_hidden: [256, 128, 64]}
    train: {pretrain_steps: 1500, actor_steps: 8000, actor_epochs: null, batch_size: 64,
            lr_actor: 0.0003, log_every: 50, ckpt_every: 250, eval_every: 0,
            out_dir: "outputs/tilt_cpu"}
  paper:               # the paper's sizes and steps (a GPU job: on a GPU when one is visible)
    train: {device: auto}
