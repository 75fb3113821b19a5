# P0 approach ball at full size: 10 learners; fuzzy Q with backup updating (rings 0.3, 0.55,
# 0.85 m; 40/40/60 episodes of 72 parallel trials), then per learner a GA of 50 FLCs x 300
# generations (pc = pm = 0.2), each FLC on 24 starts, all 10 x 50 x 24 robots in one SoccerSim
# batch; raw genes with invalid FLCs given up (P0), and the increments parametrisation compared.
trainer: approach_ball
fuzzy_q:
  stage_episodes: [40, 40, 60]
  steps: 60
ga:
  runs: 10
  population: 50
  generations: 300
  trials: 24
  parametrization: raw
compare_increments: true
fsm_fields: 1000
fsm_steps: 1500
