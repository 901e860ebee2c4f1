# CI: proves the whole pipeline runs, at toy size (seconds to a minute).
data: {n_demos: 2}
model: {down_dims: [16, 32], guider_hidden: [32, 32], critic_hidden: [32, 32], guider_steps: 10}
train: {pretrain_steps: 10, actor_steps: 10, batch_size: 8, warmup_steps: 2, log_every: 5,
        ckpt_every: 10, eval_every: 20, progress: false}
eval: {periodic_seeds: 2}
