# robosuite Lift: pick up the cube.
defaults: [task/_robomimic]
task:
  name: lift
