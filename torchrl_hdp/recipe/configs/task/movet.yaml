# Move-T (paper §VIII-A "Move-T Task", simulated: torchrl_hdp.envs.movet): push or grasp the T
# block onto its target pose (stage 1: IoU > 0.8 at the last step), then move the gripper into the
# end zone (stage 2). The paper's Move-T rows: T_o/T_p/T_a/T_r 2/16/8/8 (base.yaml's), tau_l 0.002 m, tau_r 1 deg,
# tau_f 0.0075 m, end-effector (SEef) 0.03 m, R 10, Pos+6DRot+Close predicted (10-D: the env's
# action_layout="10d"; its 5-D yaw action would wrap at +-pi, the demonstrator's yaw spans
# -0.4 .. 5.0 rad); 800 steps, 700 object points, 192 demos.
defaults: [task/_robosuite]
task:
  name: movet
  tau_l: 0.002         # m
  tau_r_deg: 1.0
  tau_f: 0.0075        # m (a quarter of the 0.03 m end-effector)
  finger_radius: 0.015 # m: half the end-effector, as the other tasks; minor noise clips to half
  max_steps: 800       # rollout limit at evaluation (paper: 800)
  final_contact: true  # the demo's last finger positions are the stage-2 objective contact
data:
  dataset: push        # push (128 demos) | grasp (64) | both (those 128 + 64; each demo one mode)
  n_demos: null        # null: the paper's sizes; else that many (both: 2/3 push, the rest grasp)
  imperfect: false     # the demonstrators' misoperations (touch, overshoot), as Push-T's
  root: outputs/data/movet   # demos of a mode in <root>/<push|grasp>[_imperfect], shared by datasets
model:
  n_points: 700        # the paper's Move-T cloud
train:
  out_dir: outputs/movet_${data.dataset}
