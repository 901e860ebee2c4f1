task: {max_steps: 12}
data: {workers: 1}
model: {n_points: 64, point_embed_dim: 16, actor_steps: 4}
train: {actor_epochs: null}
eval: {n_seeds: 5, num_envs: 5, n_rendered: 1, rendered_points: 32}
