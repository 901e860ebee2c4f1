# The robomimic tasks (Lift, Can, Square): scripted ph / mh demos or a robomimic HDF5 file.
defaults: [task/_robosuite]
task:
  max_steps: 400       # rollout limit at evaluation (paper: 400)
data:
  n_demos: null        # null: ph 200, mh 300 (the paper's tasks table)
train:
  out_dir: outputs/robomimic_${task.name}_${data.dataset}
