task:
  T_o: 2
  T_p: 16
  T_a: 8
  T_r: 8
  R: 10.0
  contact_scheme: phased
  contact_sensing: distance
  name: pusht
  obs_dim: 20
  action_dim: 2
  contact_dim: 3
  n_fingers: 1
  contact_obs_dims:
  - 18
  - 19
  tau_l: 3.0
  tau_r_deg: 1.0
  tau_f: 7.5
  finger_radius: 15.0
  max_steps: 300
  contact_margin: 3.0
data:
  seed: 0
  root: outputs/data/pusht
  n_demos: 100
  imperfect: false
model:
  down_dims:
  - 32
  - 64
  - 128
  n_res_blocks: 1
  guider_hidden:
  - 1024
  - 512
  - 256
  critic_hidden:
  - 512
  - 256
  - 128
  guider_steps: 100
  actor_steps: 10
  use_guider: true
  round_contacts: true
  guider_samples: 1
  plan_weights: fp32
  plan_compile: false
  guider_ddim: null
  actor_ddim: null
loss:
  eta: 0.001
  denoising: oneshot
  gamma: 0.95
  tau: 0.005
  noise: official
train:
  seed: 0
  schedule: sequential
  pretrain_steps: 12000
  actor_steps: 13000
  batch_size: 64
  lr_guider: 0.001
  lr_critic: 0.001
  lr_actor: 0.0003
  weight_decay: 1.0e-06
  warmup_steps: 500
  log_every: 50
  ckpt_every: 500
  logger: csv
  progress: false
  device: cpu
  compile: false
  compile_backend: inductor
  eval_every: 1300
  out_dir: outputs/pusht_cpu_win_s0
eval:
  n_seeds: 50
  periodic_seeds: 50
  parallel: false
  num_envs: 50
  batched: true
  n_rendered: 4
