# 200 demos (task/tilt.yaml). Times: TO BE MEASURED
train: {out_dir: outputs/tilt_cpu_long}
