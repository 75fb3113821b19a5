# A few learners on the right-turn corridor: a quick end-to-end check of the P1 learner.
trainer: online_fcs
maps: [maps/p1_right_turn.json]
seeds: 4
steps: 3000
log_every: 200
checkpoint_every: 1000
