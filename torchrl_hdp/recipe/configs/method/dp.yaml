# Diffusion Policy: the Actor alone, no objective contacts, no Critic.
model:
  use_guider: false
loss:
  eta: 0
