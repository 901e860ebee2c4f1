# Hierarchical Diffusion Policy: Guider (objective contacts) + Actor + Critic. base.yaml's
# model and loss sections are HDP's, so nothing changes here.
{}
