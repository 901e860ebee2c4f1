task: {max_steps: 250}     # the demonstrator needs 99-154 steps on Can
train: {out_dir: "outputs/robomimic_cpu_${task.name}_${data.dataset}"}
