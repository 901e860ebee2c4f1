# grasp demos take ~6 s each here, push ones ~20 s: the smoke run trains on grasp demos
data: {dataset: grasp, root: outputs/data/smoke_movet}
train: {out_dir: "outputs/movet_smoke_${data.dataset}"}
eval: {n_seeds: 3, num_envs: 3}
