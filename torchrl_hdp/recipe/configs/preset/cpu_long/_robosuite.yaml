# the `cpu` preset's robosuite networks; actor_steps counts the Actor's steps (no epochs)
model: {n_points: 64, point_embed_dim: 128, guider_hidden: [256, 256, 128],
        critic_hidden: [256, 128, 64]}
train: {actor_epochs: null}
