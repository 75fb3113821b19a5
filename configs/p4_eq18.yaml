# P4 experiment 1: 30 runs, eq 18 input scaling, vigilance in [0.86, 0.92] (P4: 14.55 +- 8.8 min),
# then experiment 4: each learned ensemble frozen for 10 minutes in the training room and in a
# room it has not seen. The other settings are the trainer's defaults (trainers/ensemble_tbf.py;
# the distance band 0.25-1.2 m since 2026-12-22, benchmarks/results/p4_eval_2026-12-22.md).
trainer: ensemble_tbf
map: p4_room
runs: 30
scaling: eq18
ensemble:
  rho: [0.86, 0.92]
eval_maps: [p4_room, p4_room_unseen]
threads: 1
