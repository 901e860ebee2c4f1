# Tilt (paper §VII-A-2): push a box too large to grasp to the wall, tilt it up, pinch it from the
# side and lift it. The paper's Tilt row: T_o/T_p/T_a/T_r = 2/4/2/2; 200 demos of <= 200 steps.
# The paper predicts Tilt's 7-D Pos+AA+Close action; the demonstrator's downward hand sits at
# axis-angle's |angle| = pi discontinuity (the axis flips sign), so the Actor predicts the 10-D
# layout of the other 3-D tasks (task.action_key: action10) instead.
defaults: [task/_robosuite]
task:
  name: tilt
  T_p: 4
  T_a: 2
  T_r: 2
  max_steps: 200       # rollout limit at evaluation (paper: 200)
data:
  n_demos: 200         # one demonstrator (the paper's 200 automated demos)
train:
  out_dir: outputs/tilt_${data.dataset}
