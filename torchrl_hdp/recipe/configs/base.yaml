# What every task shares. A run's config is composed, each file merged over the last:
#   base.yaml -> task/<task>.yaml (and the files its `defaults` name) -> method/<method>.yaml
#   -> preset/<preset>.yaml -> preset/<preset>/<task or its defaults>.yaml -> the command line.
# Horizons (T_o observed, T_p predicted, T_a executed, T_r macro-transition steps) and R: paper,
# Table "Hyperparameters for Tasks"; networks and optimisers: Table "Hyperparameters for Networks".
task:
  T_o: 2
  T_p: 16
  T_a: 8
  T_r: 8
  R: 10.0
  contact_scheme: phased       # phased | nearest | none (the paper's OC ablation)
  contact_sensing: distance    # distance (the authors' rule: within finger_radius +
                               # contact_margin of the object) | collision (the simulator's
                               # contacts: flagged after the step's push moved the object, so
                               # approaches get "no contact"; benchmarks/results/labels.md)
data:
  seed: 0
model:
  down_dims: [128, 256, 512]
  n_res_blocks: 1
  guider_hidden: [1024, 512, 256]
  critic_hidden: [512, 256, 128]
  guider_steps: 100
  actor_steps: 10
  use_guider: true     # false: no objective contacts (method=dp sets it with loss.eta=0)
  round_contacts: true # hand-off: Guider flags rounded to 0/1, unflagged positions 0
                       # (the authors' predict_subgoal); inference only
  guider_samples: 1    # >1: hand over the medoid of that many Guider samples (not in the
                       # paper: a mode instead of one draw); inference only
  plan_weights: fp32   # fp32 | fp16 | int8: the Actor UNet's weights while planning (fp16:
                       # weight-only half precision; int8: fbgemm's dynamic int8, activations
                       # quantised per call); inference only, benchmarks/results/planning.md
  plan_compile: false  # torch.compile each module's whole sampling chain (compiled at the
                       # first plan: minutes on a small CPU); inference only
  guider_ddim: null    # n: the Guider samples by DDIM over n of its guider_steps (null: DDPM
                       # over all of them); inference only, benchmarks/results/planning.md
  actor_ddim: null     # the same for the Actor and actor_steps
loss:
  eta: 0.001           # weight of the Critic's Q in the Actor's loss (eq. 45)
  denoising: oneshot   # oneshot (eq. 47) | iterative (eq. 46)
  gamma: 0.95
  tau: 0.005
  noise: official      # eq. 431's action noise: official (50/25/25 %, mu a std) | paper
                       # (minor/major 50/50, mu a variance)
train:
  seed: 0
  schedule: sequential # Guider + Critic first, then the Actor against the frozen Critic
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
  logger: csv
  progress: true
  device: cpu          # cpu, cuda, cuda:N, or auto (a GPU when one is visible)
  # torch.compile of each phase's loss forward + backward (built once per phase, at its
  # first step): false (eager), true (= default), or a mode: default, reduce-overhead,
  # max-autotune, max-autotune-no-cudagraphs. Same losses as eager for a seed; the first
  # steps pay the compile (benchmarks/results/trainstep.md: its time and the speed-up)
  compile: false
  compile_backend: inductor   # any torch.compile backend (aot_eager: no codegen, for tests)
eval:
  n_seeds: 50          # test seeds 100000 ... 100049
  periodic_seeds: 50   # the paper's protocol: 50 initialisations per checkpoint
  parallel: false      # ParallelEnv of single envs (worker processes) instead of SerialEnv
