# P1 experiment 5b (fig 13-16): the robot-length factor in eq 9 (adaptive mutation), on the
# right-turn corridor, 10 seeds per factor; generations until out of the corridor (at most 40). P1: the true length (1) converges fastest (4
# iterations).
trainer: online_fcs
maps: [maps/p1_right_turn.json]
seeds: 10
steps: 30000
stop: escape
max_generations: 40
fcs:
  adaptive: true
  pm: 0.5
  pc: 1.0
sweep:
  length_factor: [0.3333333, 0.5, 1.0, 2.0]
log_every: 2000
