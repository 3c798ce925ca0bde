# The Franka Panda's safety envelope (showharness_drake/safety_envelope.py):
# the widest box its tool centre may be given, in its base frame: the box
# diagrams/franka_sim.yaml is checked in. A scenario may only narrow it.
frame: panda_link0
workspace:
  min: [0.25, -0.40, 0.0]
  max: [0.80, 0.40, 0.60]
