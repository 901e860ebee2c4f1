# Push-T (pymunk): the paper's Push-T row of "Hyperparameters for Tasks".
task:
  name: pusht
  obs_dim: 20          # 9 keypoints (x, y) + agent (x, y), Diffusion Policy's low-dim obs
  action_dim: 2
  contact_dim: 3       # [x, y, flag], one finger
  n_fingers: 1
  contact_obs_dims: [18, 19]   # contacts are normalised like the agent's xy
  tau_l: 3.0           # px
  tau_r_deg: 1.0
  tau_f: 7.5           # px (a quarter of the 30 px end-effector)
  finger_radius: 15.0  # px; minor action noise is clipped to half of it
  max_steps: 300
  contact_margin: 3.0  # px (contact_sensing=distance: within finger_radius + margin of the T)
data:
  root: outputs/data/pusht
  n_demos: 200
  imperfect: false
train:
  eval_every: 10000
  out_dir: outputs/pusht
eval:
  num_envs: 50         # all 50 test seeds in one BatchedPushTEnv: one policy call per replan
  batched: true        # BatchedPushTEnv: one TorchRL step for num_envs sims (false: SerialEnv)
  n_rendered: 4        # test episodes drawn to rollouts.png and rerun/*.rrd
