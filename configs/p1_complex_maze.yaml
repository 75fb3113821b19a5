# P1 experiment 1: the complex maze (P1 fig 18) from P1's initial rule base ("forward"), 30 seeds
# in one vectorised run. P1 reports 44 GA generations to escape (49 with other initial rules),
# modifying 15 OA + 6 LWF + 6 RWF rules. The learned rule bases are then run frozen on the tight
# maze and the corridors (experiment 4, generalisation).
trainer: online_fcs
maps: [p1_complex]
seeds: 30
steps: 100000          # 0.1 s steps: 167 simulated minutes
initial: forward
fcs:
  use_ltm: true
eval_maps: [p1_tight, corridor_083, corridor_125, corridor_167]
eval_starts: 8
