data: {root: "outputs/data/smoke_${task.name}_${data.dataset}"}
train: {out_dir: "outputs/robomimic_smoke_${task.name}_${data.dataset}"}
