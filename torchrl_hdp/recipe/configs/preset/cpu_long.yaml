# Tilt's learning curve on this 2-core CPU (issue 20, item 8): the `cpu` networks with two
# residual blocks per UNet level (LeRobot's default; Actor 1.69 M parameters with the PointNet,
# `cpu`'s 0.99 M), 2.5x `cpu`'s Actor steps, a 50-seed evaluation every 5 000 Actor steps: 4
# points of ONE cosine run (its LR decays over all 20 000 steps), not 4 separate shorter runs (a
# run of 5 000 steps would end at LR 0 and score differently). Sized for Tilt (measured times and
# the 2 h budget: preset/cpu_long/tilt.yaml); the other tasks compose, untimed.
model: {down_dims: [32, 64, 128], n_res_blocks: 2}
train: {pretrain_steps: 3000, actor_steps: 20000, batch_size: 64, lr_actor: 0.0003,
        ckpt_every: 500, eval_every: 5000}
