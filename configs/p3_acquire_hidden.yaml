# P3 approach-and-acquire with the controller state (Seeking / Trapping) hidden in the teacher:
# approach the ball, then trap it under the chin. 30 robots, each with its own SOGP, the same
# teacher budget in both conditions (p3_acquire_state.yaml / p3_acquire_hidden.yaml): present for
# the first 10 s, then on request (0.5 s reaction) or to correct errors, 2 s per visit, at most
# 40 s of teaching in a 2-minute session. Then the learner alone on 4 fresh starts per run.
trainer: dogged
task:
  name: acquire
  expose_state: false
  max_steps: 900
runs: 30
session_steps: 3600
presence:
  mode: schedule
  initial_steps: 300
  request_delay: 15
  demo_steps: 60
  budget_steps: 1200
  correct_threshold: 0.5
eval_episodes: 4
