# Tilt's learning curve on this 2-core CPU (issue 20, item 8): the `cpu` networks with two
# residual blocks per UNet level (LeRobot's default), ~4x the Actor steps, and a 50-seed
# evaluation every 7 500 Actor steps (4 points of one run). Those are checkpoints of ONE cosine
# run (its LR decays over all 30 000 steps), not separate shorter runs: a run of 7 500 steps
# would end at a lower LR and score differently. Sized for Tilt; other tasks compose, untimed.
# Measured per-step times and the wall-time budget: preset/cpu_long/tilt.yaml.
model: {down_dims: [32, 64, 128], n_res_blocks: 2}
train: {pretrain_steps: 3000, actor_steps: 30000, batch_size: 64, lr_actor: 0.0003,
        ckpt_every: 500, eval_every: 7500}
