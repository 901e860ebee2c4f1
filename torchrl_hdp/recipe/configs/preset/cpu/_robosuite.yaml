model: {n_points: 64, point_embed_dim: 128, guider_hidden: [256, 256, 128],
        critic_hidden: [256, 128, 64]}
train: {pretrain_steps: 1500, actor_steps: 8000, actor_epochs: null, ckpt_every: 250,
        eval_every: 0}
