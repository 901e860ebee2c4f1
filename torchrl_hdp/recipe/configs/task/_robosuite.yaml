# The robosuite tasks (lift, can, square, tilt): two fingers, SE(3) object poses, 3-D conditioning.
task:
  tau_l: 0.02          # m: two object poses are "the same subgoal" within 2 cm ...
  tau_r_deg: 10.0      # ... and 10 degrees
  tau_f: 0.004         # m: a finger reached its objective contact (a quarter of the 0.016 m end-effector)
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
  contact_margin: 0.01 # m (contact_sensing=distance: within finger_radius + margin of the cloud)
data:
  dataset: ph          # ph (proficient demonstrator) | mh (multi-human style)  (shortcut: dataset=mh)
  root: outputs/data/${task.name}_${data.dataset}   # recipes/robomimic_dataset.py's default folder
  workers: 2           # demo generation processes (only for demos still missing)
model:
  point_encoder: pointnet_hdp   # none | pointnet_hdp | pointnet | pointnet_nobn | pointnet2 |
                                # pointnet2_nobn (pointnet_bn = pointnet): the paper's 3-D
                                # encoder comparison; none = no point cloud, object state instead
  n_points: 1024       # object points (paper's PtN)
  point_embed_dim: 256
train:
  actor_epochs: 3000   # when set, actor_steps = epochs x ceil(dataset steps / batch) (paper)
  eval_every: 20000
eval:
  num_envs: 10         # envs per SerialEnv (one batched planner call for all of them)
  n_rendered: 3        # test episodes written to rerun/*.rrd (3-D)
  rendered_points: 256 # object points drawn per step in those files
