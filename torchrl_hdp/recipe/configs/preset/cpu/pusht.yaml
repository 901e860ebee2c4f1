# 10 checkpoints of the Actor's training, each a 50-seed evaluation (the paper's protocol)
train: {pretrain_steps: 12000, actor_steps: 13000, ckpt_every: 500, eval_every: 1300,
        out_dir: outputs/pusht_cpu}
