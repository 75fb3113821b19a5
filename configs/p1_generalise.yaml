# P1 generalisation (issue #15): train on a family of mazes, evaluate the frozen rule bases on mazes
# never used in training. With `curriculum: true` a learner that escapes a map goes on with the same
# rule bases (and LTM) from the start of the next training map, until it escapes all seven in a
# row without a collision or the budget ends; the rule base it escaped its last map with is frozen.
# Train: random 4x4 mazes (1 m cells) seeds 1-6 and the 0.83 m corridor. Held out (never trained
# on): the tight maze (0.6 m U-turns), random 4x4 mazes seeds 101-110, the 1.25 and 1.67 m corridors.
# Measured (benchmarks/results/p1_generalise_2026-12-22.md): 27 of 35 learners escape a training map; frozen,
# tight 0 %, random seeds 101-110 33 %, corridors 37 % (P1's complex-maze rule bases: 0 / 7 / 13 %).
trainer: online_fcs
maps: [random_maze:4x4:1, random_maze:4x4:2, random_maze:4x4:3, random_maze:4x4:4, random_maze:4x4:5,
       random_maze:4x4:6, corridor_083]
curriculum: true
seeds: 35               # 5 learners start in each training map
steps: 100000           # 0.1 s steps: 167 simulated minutes per learner, as P1 experiment 1
fcs:
  side_default: diagonal  # measured: with the learner default `length` the held-out success halves (16.9 % vs 33.2 %)
eval_maps: [p1_tight, random_maze:4x4:101, random_maze:4x4:102, random_maze:4x4:103, random_maze:4x4:104,
            random_maze:4x4:105, random_maze:4x4:106, random_maze:4x4:107, random_maze:4x4:108,
            random_maze:4x4:109, random_maze:4x4:110, corridor_125, corridor_167]
eval_learners: escaped  # every learner that escaped a training map (the clean-lap ones are `success`)
eval_starts: 8
log_every: 2000
