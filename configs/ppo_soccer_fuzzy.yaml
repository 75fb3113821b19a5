# PPO with a fuzzy actor on the legged soccer robot at the primitive level: a Categorical over the
# 18 walking commands, one logit per command per rule (36 rules over ball bearing, distance and
# confidence and the target goal's bearing). Reward: P2's dense terms (robot-ball distance and
# ball-bearing progress) plus 10 when the target goal falls (-10 own goal), which ends the episode.
# 16 fields x 256 steps per iteration, 40 iterations = 163 840 frames; evaluation on 64 fields.
# The README's soccer rows: python benchmarks/ppo_compare.py soccer (seeds 0..2, and the random
# and scripted baselines), or fuzzyrl train configs/ppo_soccer_fuzzy.yaml seed=K.
trainer: ppo
env: soccer
actor: fuzzy
num_envs: 16
episode_steps: 256
iterations: 40
eval_envs: 64
threads: 1
