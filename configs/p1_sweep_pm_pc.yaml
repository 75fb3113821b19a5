# P1 experiment 5a (fig 12): fixed mutation rate pm x crossover probability pc on the right-turn
# corridor (fig 11), 10 seeds per cell, one batched run of 7 x 6 x 10 = 420 learners. "Learned
# the turn" = out of the corridor past the turn; a learner that needs more than 40 GA generations
# (or 30 000 steps) counts as no solution. (Stopping at the first solved situation instead would
# measure the halving of eq 10's distance after 6 generations, not the turn.) P1: no solution at pm 0, 0.1 and 1.0; fastest at
# pc 1.0 with pm 0.5 (4 iterations) and 0.7.
trainer: online_fcs
maps: [maps/p1_right_turn.json]
seeds: 10
steps: 30000
stop: escape
max_generations: 40
fcs:
  adaptive: false
sweep:
  pm: [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0]
  pc: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
log_every: 2000
