# The Franka Research 3's safety envelope (showharness_drake/safety_envelope.py),
# in its base frame: the Panda's (panda_arm_hand.envelope.yaml, the box
# diagrams/franka_sim.yaml is checked in); the FR3 has the Panda's link
# lengths and reach. A scenario (franka_hardware.yaml) may only narrow it.
frame: panda_link0
workspace:
  min: [0.25, -0.40, 0.0]
  max: [0.80, 0.40, 0.60]
