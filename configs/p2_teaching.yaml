# P2 main protocol: 30 learners (seeds) through teaching (5 scripted lessons, one per play, off-line
# Q-learning at the end of each), 30 greedy trials, 30 autonomous episodes of on-line Q(lambda)
# (alpha 0.1, eps 1 %, lambda 0.9, gamma 0.9) and 30 greedy trials, in one vectorised run.
# The other settings (rewards, the scripted coach) are the trainer's defaults (trainers/q_teaching.py).
trainer: q_teaching
learners: 30
teaching: true
learner:
  alpha: 0.1
  eps: 0.01
  lam: 0.9
  gamma: 0.9
threads: 1
