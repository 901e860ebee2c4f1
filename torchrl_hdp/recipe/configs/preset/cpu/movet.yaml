# the paper's dataset sizes (data.n_demos: null); the 800-step episodes at 5 Hz make the
# evaluation the long part (docs/recipes.md)
data: {n_demos: null}
train: {out_dir: "outputs/movet_cpu_${data.dataset}"}
