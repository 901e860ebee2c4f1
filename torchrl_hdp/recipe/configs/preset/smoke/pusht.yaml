task: {max_steps: 16}
data: {root: outputs/data/pusht_smoke}
train: {out_dir: outputs/pusht_smoke}
eval: {num_envs: 25, n_rendered: 2}   # all 50 test seeds, short episodes
