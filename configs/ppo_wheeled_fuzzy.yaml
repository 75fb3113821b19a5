# PPO (TorchRL Collector, GAE, ClipPPOLoss) with a flat fuzzy actor: maze escape in p1_complex
# from random starts; 32 robots x 256 steps per iteration.
trainer: ppo
env: wheeled
actor: fuzzy
map: p1_complex
num_envs: 32
episode_steps: 256
iterations: 40
threads: 1
