# 200 demos (task/tilt.yaml). CPU time per step (time.process_time, niced, the presets interleaved
# in one process on Tilt demos: 24 steps each after 8 warm-up ones, at load ~9 on the 2 cores,
# 2026-12-22; the machine gave niced jobs 1-3 % of a core, so no longer run): Actor step `cpu`
# HDP 0.115 s, `cpu_long` HDP 0.167 s (1.45x), `cpu_long` Diffusion Policy 0.148 s; Guider +
# Critic step 0.112 s (not cheap: three PointNets). `cpu`'s Tilt runs took 0.18 s of wall per step
# (9 500 in 29 min), 1.57x that CPU time; at that ratio HDP here trains 3 000 x 0.18 s + 20 000 x
# 0.26 s = 9 + 87 min, plus 5 evaluations of 50 seeds x 200 steps (~3 min each: the 4 periodic
# ones and the final one, which repeats the last) = ~1 h 50 min; Diffusion Policy ~1 h 35 min.
train: {out_dir: outputs/tilt_cpu_long}
