# The README's PPO comparison, P1 HFLC actor (learnable sets and consequents): escape from Hoffmann's benchmark (P1 fig 25: two walls
# between the starts and the goal disc, so the robot turns left, right and left again; about 7 m
# at up to 0.3 m/s) from a random one of its two start poses with jitter (0.1 m, 0.5 rad).
# 32 robots x 512 steps (51.2 s episodes) per iteration, 25 iterations = 409 600 frames.
# Reproduce a row: fuzzyrl train configs/ppo_escape_p1_hflc.yaml seed=K (K = 0..4), or all of them
# with the table: python benchmarks/ppo_compare.py escape
trainer: ppo
env: wheeled
actor: p1_hflc
map: hoffmann
num_envs: 32
episode_steps: 512
start_jitter: [0.10, 0.50]
iterations: 25
eval_envs: 64
threads: 1
