# robosuite PickPlaceCan: put the can in its bin (the paper's Can row).
defaults: [task/_robomimic]
task:
  name: can
