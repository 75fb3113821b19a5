# PPO with a fuzzy actor on the legged soccer robot at the primitive level (18 walking
# commands; one logit per command per rule); 16 fields x 256 steps per iteration.
trainer: ppo
env: soccer
actor: fuzzy
num_envs: 16
episode_steps: 256
iterations: 20
eval_envs: 16
threads: 1
