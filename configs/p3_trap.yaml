# P3 trap: inputs the head pose (pan, tilt, mouth), outputs the desired angles and the ternary
# indicator {Trap, NoTrap, Unknown} (the sensed mouth, propped open by a caught ball, tells).
# 30 robots, each with its own SOGP; whole 1.5 s episodes are demonstrated one at a time (half
# of the starts have the ball under the chin) and the learner alone is evaluated on 8 fresh
# starts per run after 1, 2, 3, 4, 6 and 8 demonstrations: "how many demonstrations".
trainer: dogged
task:
  name: trap
  max_steps: 45
runs: 30
eval_after_demos: [1, 2, 3, 4, 6, 8]
eval_episodes: 8
