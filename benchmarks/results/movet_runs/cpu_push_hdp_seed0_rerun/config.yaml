task:
  T_o: 2
  T_p: 16
  T_a: 8
  T_r: 8
  R: 10.0
  contact_scheme: phased
  contact_sensing: distance
  tau_l: 0.002
  tau_r_deg: 1.0
  tau_f: 0.0075
  finger_radius: 0.015
  n_fingers: 2
  contact_dim: 8
  proprio_dim: 13
  contact_obs_dims:
  - 7
  - 8
  - 9
  - 10
  - 11
  - 12
  action_key: action10
  action_dim: 10
  raw_action: false
  object_key: object_state
  contact_margin: 0.01
  name: movet
  max_steps: 800
  final_contact: true
data:
  seed: 0
  dataset: push
  root: outputs/data/movet
  workers: 2
  n_demos: null
  imperfect: false
model:
  down_dims:
  - 32
  - 64
  - 128
  n_res_blocks: 1
  guider_hidden:
  - 256
  - 256
  - 128
  critic_hidden:
  - 256
  - 128
  - 64
  guider_steps: 100
  actor_steps: 10
  use_guider: true
  round_contacts: true
  guider_samples: 1
  plan_weights: fp32
  plan_compile: false
  point_encoder: pointnet_hdp
  n_points: 64
  point_embed_dim: 128
loss:
  eta: 0.001
  denoising: oneshot
  gamma: 0.95
  tau: 0.005
  noise: official
train:
  seed: 0
  schedule: sequential
  pretrain_steps: 1500
  actor_steps: 8000
  batch_size: 64
  lr_guider: 0.001
  lr_critic: 0.001
  lr_actor: 0.0003
  weight_decay: 1.0e-06
  warmup_steps: 500
  log_every: 50
  ckpt_every: 250
  logger: csv
  progress: false
  device: cpu
  compile: false
  compile_backend: inductor
  actor_epochs: null
  eval_every: 0
  out_dir: outputs/movet_cpu_push_hdp
eval:
  n_seeds: 50
  periodic_seeds: 50
  parallel: false
  num_envs: 10
  n_rendered: 3
  rendered_points: 256
