# P0 approach ball, a few-minute smoke run: 2 learners, short structure learning, GA 10 x 5 gens.
trainer: approach_ball
fuzzy_q:
  stage_episodes: [3, 3, 3]
  steps: 40
ga:
  runs: 2
  population: 10
  generations: 5
  trials: 6
fsm_fields: 50
fsm_steps: 300
