# P4 experiment 2: 30 runs, eq 19 input scaling, vigilance in [0.80, 0.92] (P4: 6.61 +- 4.45 min),
# then the frozen ensembles in the training room and in the unseen room (experiment 4). The other
# settings are the trainer's defaults (distance band 0.25-1.2 m since 2026-12-22).
trainer: ensemble_tbf
map: p4_room
runs: 30
scaling: eq19
ensemble:
  rho: [0.80, 0.92]
eval_maps: [p4_room, p4_room_unseen]
threads: 1
