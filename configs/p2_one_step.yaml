# P2 ablation: one-step Q-learning (lambda = 0) instead of Q(lambda) in phase 3; teaching as in
# the main protocol.
trainer: q_teaching
learners: 30
teaching: true
learner:
  lam: 0.0
threads: 1
