# P4 experiment 3: experiment 1 without the U gate in the vote (U still decides where policies
# mutate). P4: learning is slower without it (no figure given). Distance band: the default,
# 0.25-1.2 m since 2026-12-22 (there U helps: benchmarks/results/p4_band_2026-12-22.md).
trainer: ensemble_tbf
map: p4_room
runs: 30
scaling: eq18
ensemble:
  rho: [0.86, 0.92]
  gate: false
threads: 1
