# 200 demos (task/tilt.yaml). Time per step, measured niced with the presets interleaved in one
# process on Tilt demos (2026-12-22): CPU time (time.process_time) per Actor step, at load ~9 on
# the 2 cores (24 steps each after 8 warm-up ones) / at load 1-3 (60 after 15): `cpu` HDP 0.115 /
# 0.097 s, `cpu_long` HDP 0.167 / 0.131 s (1.35-1.45x), `cpu_long` Diffusion Policy 0.148 /
# 0.115 s; Guider + Critic step 0.112 / 0.082 s (not cheap: three PointNets). Wall per Actor step
# at load 1-3: `cpu` 0.20 s (its Tilt runs: 0.18 s, 9 500 steps in 29 min), `cpu_long` HDP
# 0.26 s, Diffusion Policy 0.23 s. So HDP here trains 3 000 x ~0.17 s + 20 000 x 0.26 s = 9 + 87
# min, plus 5 evaluations of 50 seeds x 200 steps (~3 min each, as `cpu`'s: the 4 periodic ones
# and the final one, which repeats the last) = ~1 h 50 min; Diffusion Policy ~1 h 35 min.
train: {out_dir: outputs/tilt_cpu_long}
