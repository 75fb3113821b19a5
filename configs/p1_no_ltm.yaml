# P1 experiment 2: the complex maze without the long-term memory. P1 reports 80 iterations.
trainer: online_fcs
maps: [p1_complex]
seeds: 30
steps: 100000
fcs:
  use_ltm: false
