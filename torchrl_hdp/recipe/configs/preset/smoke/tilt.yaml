data: {root: outputs/data/smoke_tilt}
train: {out_dir: outputs/tilt_smoke}
eval: {n_seeds: 3, num_envs: 3}
