# P2 ablation: no teaching. Phases 2-4 of the main protocol with phase 1 skipped: the greedy
# trials of phase 2 and the autonomous episodes of phase 3 start from zero Q.
trainer: q_teaching
learners: 30
teaching: false
learner:
  lam: 0.9
threads: 1
