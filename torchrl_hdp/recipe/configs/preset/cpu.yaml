# This 2-core CPU: a real but small run (times: docs/recipes.md).
data: {n_demos: 100}
model: {down_dims: [32, 64, 128]}
train: {batch_size: 64, lr_actor: 0.0003, log_every: 50}
