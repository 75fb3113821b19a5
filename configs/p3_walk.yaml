# P3 walk: inputs the 12 sensed motor angles (4 legs x 3 joints of the kinematic quadruped,
# envs/legged/p3_walk.py) and 2 joystick axes (forward, turn), outputs the next 12 commanded
# angles; the teacher is an open-loop trot whose stride follows the joystick (a new scheduled
# joystick value every 3 s). 30 robots, each with its own SOGP (P3's capacity 900), taught for
# 2 simulated minutes: the teacher is there for the first 10 s, then comes when the robot
# requests a demonstration or when its body has been off the joystick's course (normalised
# velocity error > 0.3) for 0.5 s (a person watching it walk), 2 s per visit. Then the learner
# alone on 2 fresh 30 s episodes per run, with joystick sequences not used in teaching.
trainer: dogged
task:
  name: walk
  max_steps: 900
  angle_scale: 1.0
  stick_scale: 0.35
runs: 30
session_steps: 3600
presence:
  mode: schedule
  initial_steps: 300
  request_delay: 15
  demo_steps: 60
  correct_threshold: 0.3
eval_episodes: 2
