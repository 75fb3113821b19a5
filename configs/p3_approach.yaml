# P3 approach ball: inputs the ball blob (h, v, s) from the head camera, outputs the walk
# parameters (forward, strafe, turn) and the head tilt. 30 robots, each with its own SOGP,
# taught for 2 simulated minutes: the teacher is there for the first 10 s, then comes when the
# robot requests a demonstration (after a 0.5 s reaction) or when it errs (a scripted person
# correcting it, P3 IV-C), 2 s per visit. Then the learner alone on 4 fresh starts per run.
trainer: dogged
task:
  name: approach
  max_steps: 600
runs: 30
session_steps: 3600
presence:
  mode: schedule
  initial_steps: 300
  request_delay: 15
  demo_steps: 60
  correct_threshold: 0.5
eval_episodes: 4
