# robosuite NutAssemblySquare: put the square nut on its peg (the paper's Square row).
defaults: [task/_robomimic]
task:
  name: square
