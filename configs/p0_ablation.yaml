# P0's ablation (benchmarks/p0_ablation.py): the AB sets tuned by the GA, by PPO (TorchRL, on the
# simulator) and by back-propagation (differentiable kinematic model), 10 seeds each from the same
# structured FLCs, the same 12 training starts and the same budget of 480 000 simulator steps per
# seed (about 60 GA generations of 50 x 12 trials); p0_cpu's sizes otherwise. `fuzzyrl train` runs
# it too (GA for ga.generations, then both ablations; PPO with ppo.sim_steps).
trainer: approach_ball
fuzzy_q:
  stage_episodes: [40, 40, 60]
  steps: 50
ga:
  runs: 10
  population: 50
  generations: 60
  trials: 12
  parametrization: raw
compare_increments: true
gradient:
  enabled: true
  iterations: 800   # 800 x 12 starts x 50 steps = 480 000 model steps per seed
ppo:
  enabled: true
  sim_steps: 480000
  envs_per_seed: 96  # 8 per training start: 4 800 frames per seed per iteration, 100 iterations
  minibatch: 1200
  epochs: 4
fsm_fields: 0
