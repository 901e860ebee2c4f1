train: {out_dir: outputs/tilt_cpu}
