# P0 approach ball sized for a loaded 2-core CPU (about 25 min): as p0_approach_ball.yaml
# (10 learners, GA 50 x 300 generations, pc = pm = 0.2, raw and increments), but 12 starts per
# FLC instead of 24 and trials of at most 50 steps instead of 60.
trainer: approach_ball
fuzzy_q:
  stage_episodes: [40, 40, 60]
  steps: 50
ga:
  runs: 10
  population: 50
  generations: 300
  trials: 12
  parametrization: raw
compare_increments: true
fsm_fields: 1000
fsm_steps: 1500
